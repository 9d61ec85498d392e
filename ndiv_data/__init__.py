"""ndiv_data: simulate physical manipulation tasks with Warp and write versioned HDF5 datasets.

Importing this package never imports torch, JAX or TensorFlow; the loaders import their framework
when they are used.
"""
__version__ = "0.1.0"


def open(path):  # noqa: A001 - the natural name for a reader entry point
    """Open an ndiv dataset file for reading (see ndiv_data.io.reader.NdivDataset)."""
    from ndiv_data.io.reader import NdivDataset

    return NdivDataset(path)
