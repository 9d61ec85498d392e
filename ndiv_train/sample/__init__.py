"""A trained run as a Python object (trained_run.py) and `ndiv-train sample`'s file (samples_h5.py).

    from ndiv_train.sample import load_run
    run = load_run("runs/ball-ndiv-s0")
"""
from ndiv_train.sample.trained_run import TrainedRun, load_run

__all__ = ["TrainedRun", "load_run"]
