"""Reading and writing ndiv dataset files (see specs/dataset.md)."""
