"""Loaders for PyTorch, JAX, TensorFlow and Hugging Face `datasets` (docs/loading.md).

Each framework is optional: `ndiv_data.loaders.torch`, `.jax`, `.tf` and `.hf` import theirs inside
their functions, so importing ndiv_data (or this package) never imports torch, jax or tensorflow.
The shared numpy part is `core.RowReader`.
"""
from ndiv_data.loaders.core import FIELDS, LoaderOptions, RowReader, make_options

__all__ = ["FIELDS", "LoaderOptions", "RowReader", "make_options"]
