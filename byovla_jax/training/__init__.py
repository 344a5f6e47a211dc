"""Training the policies this project ships (the kitchenette's small Octo)."""
