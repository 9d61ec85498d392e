"""Training: the config, the run folder, the training data, one step of each kind, and the loop (fit.py).

Never imports ndiv_train.sample or ndiv_train.evaluation (tests/test_packaging.py): a run is trained
without any of the evaluation code.
"""
