"""Evaluation against the dense ground truth (specs/evaluation.md): truth.py reads it, references.py
makes the reference rows, method_rows.py turns a trained run into rows, metrics.py and scoring.py score
them, evaluate.py runs the loop, report.py and figures.py turn eval.json files into Table 1 and figures."""
