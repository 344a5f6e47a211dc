"""Offline sensitivity sweeps and threshold calibration over datasets of frames.

    frames.py     frame sources by name (``FRAME_SOURCES``: "rlds", "kitchenette")
    runner.py     ``run_sweep``: batched, sharded probes of every frame x region -> JSONL rows
    batching.py   ``BatchProber``: one jitted step per batch of frames, sharded over a mesh
    results.py    the JSONL results file (append, resume, read)
    calibrate.py  thresholds from sweep rows (the paper's third-quartile rule)
    analysis.py   plots for the notebook: Delta distributions with tau, heat maps
"""
