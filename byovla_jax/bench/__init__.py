"""Timing benchmarks, apart from the library: each called by a thin script in ``experiments/``.

    probe.py (+ probe_models, probe_report, probe_step, probe_release)   the probe against
                  the release's schedule and the limit of R + 1 forward passes; a full
                  BYOVLA step
    octo.py       Octo's forward pass (Small / Base sizes)
    sam3.py       SAM3 detection against tracking (random weights)
    gradcam.py    GradCAM's maps against a forward pass
"""
