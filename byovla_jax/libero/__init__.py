"""LIBERO on MuJoCo: the second simulator behind the benchmark (the ``libero`` extra).

    suites.py    suite names, horizons, tasks (BDDL file, instruction), bundled initial states
    env.py       LiberoEnv: one task on one MuJoCo simulation; reset a trial (a bundled
                 initial state, or a scene from LIBERO's placement sampler), step, render at
                 policy calls, proprioception, regions, the oracle's re-render, success
    scene.py     named regions from the BDDL file and MuJoCo's segmentation
    vector.py    LiberoBatch: several environments stepped together, one trial each
    environment.py  LiberoEnvironment, the benchmark's Environment over a LiberoBatch, and
                 ORACLE, its FrameOracle (true regions; re-render without objects)
    expert.py    a scripted pick-and-place expert reading the simulator's true poses
    grasp.py     where and how it grasps (MuJoCo geometry: yaw, rim, clearance)
    demos.py     expert demonstrations as RLDS episodes; collect.py: resumable shards
    backend.py   LIBERO and MuJoCo imported on first use, with one-line errors
    protocol.py  the frozen protocol: conditions, splits of the bundled states, keys, tau
    simulator.py LIBERO, the benchmark's Simulator (batches of trials, removal frames)
    evaluation.py, eval_config.py, main_job.py   the benchmark run, its settings, its CLI
                 (``python experiments/libero_eval.py``, ``python -m byovla_jax.libero``)
    policy.py    where the shipped policy is (assets/libero_octo); training.py: its data

Nothing here imports LIBERO or MuJoCo until an environment is made, so the package
imports without the extra; making one without it raises ``LiberoMissing``, whose one line
says how to install it:

    pip install -e '.[libero]'
    pip uninstall -y opencv-python          # LIBERO pulls it; its cv2 shadows the headless one
    pip install --force-reinstall --no-deps opencv-python-headless   # the shared cv2 files back

(opencv-python and opencv-python-headless write the same ``cv2/`` folder: whichever was
installed last is the cv2 Python imports, and uninstalling one deletes the other's files.
LIBERO itself renders through MuJoCo and needs no cv2.)
"""

from byovla_jax.libero.backend import LiberoGLError, LiberoMissing, require_libero

__all__ = ["LiberoGLError", "LiberoMissing", "require_libero"]
