"""PyTorch: a map-style torch.utils.data.Dataset over an ndiv file, and a DataLoader with good defaults.

torch is imported inside the functions only. The Dataset class is built on first use and pickles
by rebuilding from its RowReader, so it crosses into spawned workers too; the h5py handle is opened
lazily in each worker (core.RowReader).
"""
from __future__ import annotations

from ndiv_data.loaders.core import RowReader, make_options

_CLASS = None


def _dataset_class():
    global _CLASS
    if _CLASS is not None:
        return _CLASS
    import torch
    from torch.utils.data import Dataset

    class NdivTorchDataset(Dataset):
        """Rows of an ndiv file as dicts of tensors: state, state_image, action, next_state, next_image, state_index."""

        def __init__(self, reader: RowReader):
            self.reader = reader
            self.info = reader.info

        def __len__(self) -> int:
            return len(self.reader)

        def __getitem__(self, index: int) -> dict:
            return {k: torch.from_numpy(v) for k, v in self.reader.sample(int(index)).items()}

        def __getitems__(self, indices: list) -> list:
            # One batched read per DataLoader batch (torch calls this when it exists). The result
            # is a list of samples, as any collate_fn expects, that also carries the stacked batch
            # so that collate_batch skips re-stacking.
            batch = {k: torch.from_numpy(v) for k, v in self.reader.batch(indices).items()}
            return _Batch(batch, len(indices))

        def __reduce__(self):
            return _rebuild, (self.reader,)

    _CLASS = NdivTorchDataset
    return _CLASS


class _Batch(list):
    """Samples of one batch (a list, for any collate_fn) with the already stacked tensors in `.stacked`."""

    def __init__(self, stacked: dict, size: int):
        super().__init__({k: v[i] for k, v in stacked.items()} for i in range(size))
        self.stacked = stacked


def collate_batch(samples):
    """DataLoader collate_fn: the stacked tensors of a batch read by __getitems__, else default_collate."""
    if isinstance(samples, _Batch):
        return samples.stacked
    from torch.utils.data import default_collate

    return default_collate(samples)


def _rebuild(reader: RowReader):
    return _dataset_class()(reader)


def torch_dataset(path, **options):
    """A torch Dataset over `path`; options as in ndiv_data.loaders.core.LoaderOptions."""
    return _dataset_class()(RowReader(path, make_options(**options)))


def torch_loader(path, batch_size: int = 64, shuffle: bool = True, num_workers: int = 2, seed: int = 0,
                 pin_memory: bool | None = None, drop_last: bool = False, **options):
    """A DataLoader over torch_dataset(path): persistent workers, memory pinned when a GPU exists."""
    import torch
    from torch.utils.data import DataLoader

    from ndiv_data.errors import DatasetError

    if batch_size <= 0 or num_workers < 0:
        raise DatasetError(f"batch_size must be positive and num_workers >= 0, got {batch_size} and {num_workers}")
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(
        torch_dataset(path, **options),
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=num_workers,
        persistent_workers=num_workers > 0,
        pin_memory=torch.cuda.is_available() if pin_memory is None else pin_memory,
        drop_last=drop_last,
        generator=generator,
        collate_fn=collate_batch,
    )
