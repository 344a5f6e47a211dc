"""Step 3 of Algorithm 1: edit sensitive task-irrelevant regions."""
