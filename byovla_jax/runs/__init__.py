"""Runners: whole jobs over the package, each called by a thin script in ``experiments/``.

    sweep.py, frames.py, results.py   offline sensitivity sweeps (frames -> Delta rows, JSONL)
    calibrate.py, analysis.py         thresholds from sweep rows; plots for the notebook
    single_image.py                   BYOVLA on one image file
    kitchenette_eval.py (+ _report)   the closed-loop kitchenette benchmark
    bench_probe.py (+ _report),       timings of the probe, Octo and GradCAM
      bench_octo.py, gradcam_timing.py
    demo.py, gradcam_figure.py        the smallest end-to-end run; the GradCAM figure
    components.py, cli.py             parts built by name; the scripts' flag conventions
"""
