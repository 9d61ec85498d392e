"""An HDF5 file driver of ndiv's own, in Python: HDF5 writes straight to the disk and never sees a write fail.

HDF5 handles a failed write badly: on a full disk its C library raises a bare OSError at best and
crashes the process at worst (a segfault in the file-close path). This driver does the file's I/O
with os.pwrite / os.preadv. When a write fails (no space, a quota, a file-size limit, an I/O error)
it records the error, and from then on accepts every write: raw data is dropped, metadata is kept in
memory so that HDF5 reads back what it wrote. HDF5 goes on and closes the file cleanly, and
`DiskFile.raise_error()` raises the recorded error once it has (io/h5write.py turns a full disk into
one error line and removes the file). Memory does not grow with the file: the bytes go to the disk
as HDF5 hands them over.

The driver declares the features of HDF5's default POSIX driver (sec2), as that driver reports them
(metadata aggregation and accumulation, data sieving, small-data aggregation), less the POSIX file
handle and SWMR, which it does not offer, and sec2's free-list map. HDF5 places every object by
these features, so the file is byte for byte the one sec2 writes (and the in-memory core driver,
which has the same features). h5py's Python file-object driver declares no features, and HDF5 lays
its files out differently.

A driver is a C struct of callbacks (H5FD_class_t); its layout is that of HDF5 1.14 (struct version
1), built with ctypes against the HDF5 library h5py loaded. `available()` is False where that does
not hold (another HDF5 version, no /proc/self/maps to find the library, a refused registration).
"""
from __future__ import annotations

import ctypes
import os
import re
from contextlib import contextmanager
from typing import Iterator

import h5py

DRIVER_NAME = "ndiv_disk"
_CLASS_VERSION = 1  # H5FD_CLASS_VERSION of HDF5 1.14
_DRIVER_VALUE = 0x1D1  # H5FD_class_value_t: 256..511 are for drivers outside the HDF5 library
_NOT_OFFERED = 0x80 | 0x1000 | 0x20  # H5FD_FEAT_POSIX_COMPAT_HANDLE, _SUPPORTS_SWMR_IO, _IGNORE_DRVRINFO
_MEM_DRAW = 3  # H5FD_MEM_DRAW: raw data; the other kinds are metadata
_FL_MAP = (1, 1, 1, 3, 3, 1, 1)  # H5FD_FLMAP_DICHOTOMY (sec2's): metadata and raw data in two free lists
_ACC_TRUNC = 0x0002
_HANDLE_BYTES = 256  # room for HDF5's H5FD_t (about 90 bytes), which HDF5 fills in

_haddr, _hid, _herr, _mem, _size, _ptr = (ctypes.c_uint64, ctypes.c_int64, ctypes.c_int, ctypes.c_int,
                                          ctypes.c_size_t, ctypes.c_void_p)
_OPEN = ctypes.CFUNCTYPE(_ptr, ctypes.c_char_p, ctypes.c_uint, _hid, _haddr)
_CLOSE = ctypes.CFUNCTYPE(_herr, _ptr)
_QUERY = ctypes.CFUNCTYPE(_herr, _ptr, ctypes.POINTER(ctypes.c_ulong))
_GET_ADDR = ctypes.CFUNCTYPE(_haddr, _ptr, _mem)
_SET_EOA = ctypes.CFUNCTYPE(_herr, _ptr, _mem, _haddr)
_IO = ctypes.CFUNCTYPE(_herr, _ptr, _mem, _hid, _haddr, _size, _ptr)
_TRUNCATE = ctypes.CFUNCTYPE(_herr, _ptr, _hid, ctypes.c_bool)


class _Class(ctypes.Structure):
    """H5FD_class_t of HDF5 1.14 (H5FDdevelop.h); the callbacks ndiv does not need stay NULL."""

    _fields_ = [
        ("version", ctypes.c_uint), ("value", ctypes.c_int), ("name", ctypes.c_char_p), ("maxaddr", _haddr),
        ("fc_degree", ctypes.c_int), ("terminate", _ptr), ("sb_size", _ptr), ("sb_encode", _ptr),
        ("sb_decode", _ptr), ("fapl_size", _size), ("fapl_get", _ptr), ("fapl_copy", _ptr), ("fapl_free", _ptr),
        ("dxpl_size", _size), ("dxpl_copy", _ptr), ("dxpl_free", _ptr), ("open", _OPEN), ("close", _CLOSE),
        ("cmp", _ptr), ("query", _QUERY), ("get_type_map", _ptr), ("alloc", _ptr), ("free", _ptr),
        ("get_eoa", _GET_ADDR), ("set_eoa", _SET_EOA), ("get_eof", _GET_ADDR), ("get_handle", _ptr),
        ("read", _IO), ("write", _IO), ("read_vector", _ptr), ("write_vector", _ptr), ("read_selection", _ptr),
        ("write_selection", _ptr), ("flush", _ptr), ("truncate", _TRUNCATE), ("lock", _ptr), ("unlock", _ptr),
        ("del", _ptr), ("ctl", _ptr), ("fl_map", ctypes.c_int * 7),
    ]


class DiskFile:
    """The disk side of one HDF5 file being written: its descriptor, HDF5's end of address, the first error."""

    def __init__(self, path):
        self.path = os.fspath(path)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o666)
        self.eoa = self.eof = 0
        self.error: BaseException | None = None
        self.kept: list[tuple[int, bytes]] = []  # metadata written after the error, for HDF5 to read back
        self.handles: list = []  # the H5FD_t blocks handed to HDF5, alive as long as this object

    def fail(self, exc: BaseException) -> None:
        if self.error is None:
            self.error = exc

    def write(self, kind: int, addr: int, data: memoryview) -> None:
        if self.error is None:
            try:
                done = 0
                while done < len(data):
                    done += os.pwrite(self.fd, data[done:], addr + done)
            except BaseException as exc:  # a full disk, a file-size limit, an I/O error: HDF5 never hears of it
                self.fail(exc)
        if self.error is not None and kind != _MEM_DRAW:
            self.kept.append((addr, bytes(data)))
        self.eof = max(self.eof, addr + len(data))

    def read(self, addr: int, data: memoryview) -> None:
        got = 0
        try:
            while got < len(data):
                count = os.preadv(self.fd, [data[got:]], addr + got)
                if count == 0:
                    break
                got += count
        except BaseException as exc:
            self.fail(exc)
        data[got:] = bytes(len(data) - got)  # past the end of the file: zeros, as sec2 reads them
        for at, kept in self.kept:
            lo, hi = max(at, addr), min(at + len(kept), addr + len(data))
            if lo < hi:
                data[lo - addr:hi - addr] = kept[lo - at:hi - at]

    def truncate(self) -> None:
        if self.eoa != self.eof:  # sec2's: the file ends where HDF5's address space does
            if self.error is None:
                try:
                    os.ftruncate(self.fd, self.eoa)
                except BaseException as exc:
                    self.fail(exc)
            self.eof = self.eoa

    def raise_error(self) -> None:
        """Raise the first error the writes met, if any (call it once HDF5 has closed the file)."""
        if self.error is not None:
            error, self.error = self.error, None
            raise error


_pending: dict[str, DiskFile] = {}  # path -> the file HDF5 is about to open
_handles: dict[int, DiskFile] = {}  # address of an H5FD_t -> its file
_driver: dict = {}  # "id" once registered, "error" when it cannot be


def _bytes_at(address: int, size: int) -> memoryview:
    return memoryview((ctypes.c_char * size).from_address(address)).cast("B")


def _open(name, flags, _fapl, _maxaddr):
    try:
        disk = _pending[os.fsdecode(name)]
        handle = ctypes.create_string_buffer(_HANDLE_BYTES)
        disk.handles.append(handle)
        _handles[ctypes.addressof(handle)] = disk
        if flags & _ACC_TRUNC:
            os.ftruncate(disk.fd, 0)
        disk.eof = os.fstat(disk.fd).st_size
        return ctypes.addressof(handle)
    except BaseException:
        return None  # HDF5 reports that the file cannot be opened; nothing has been written


def _close(handle):
    _handles.pop(handle, None)
    return 0


def _query(_handle, flags):
    if flags:
        flags[0] = _driver.get("features", 0)
    return 0


def _get_eoa(handle, _kind):
    return _handles[handle].eoa


def _set_eoa(handle, _kind, addr):
    _handles[handle].eoa = addr
    return 0


def _get_eof(handle, _kind):
    return _handles[handle].eof


def _read(handle, _kind, _dxpl, addr, size, buf):
    disk = _handles[handle]
    try:
        disk.read(addr, _bytes_at(buf, size))
    except BaseException as exc:  # e.g. an interrupt whose handler raised here: it is raised after the close
        disk.fail(exc)
    return 0


def _write(handle, kind, _dxpl, addr, size, buf):
    disk = _handles[handle]
    try:
        disk.write(kind, addr, _bytes_at(buf, size))
    except BaseException as exc:
        disk.fail(exc)
    return 0


def _truncate(handle, _dxpl, _closing):
    disk = _handles[handle]
    try:
        disk.truncate()
    except BaseException as exc:
        disk.fail(exc)
    return 0


_CALLBACKS = dict(open=_OPEN(_open), close=_CLOSE(_close), query=_QUERY(_query), get_eoa=_GET_ADDR(_get_eoa),
                  set_eoa=_SET_EOA(_set_eoa), get_eof=_GET_ADDR(_get_eof), read=_IO(_read), write=_IO(_write),
                  truncate=_TRUNCATE(_truncate))  # module-level: HDF5 keeps pointers to them


def _hdf5_library() -> ctypes.CDLL:
    """The HDF5 library h5py runs on: a loaded libhdf5 that knows h5py's property-list ids."""
    probe = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    with open("/proc/self/maps") as maps:
        paths = {line.split(None, 5)[5].strip() for line in maps if len(line.split(None, 5)) == 6}
    for path in sorted(p for p in paths if re.match(r"libhdf5[-.]", os.path.basename(p))):
        lib = ctypes.CDLL(path)
        lib.H5Pget_driver.restype, lib.H5Pget_driver.argtypes = _hid, [_hid]
        if lib.H5Pget_driver(probe.id) == probe.get_driver():
            return lib
    raise OSError("the HDF5 library h5py uses is not among the loaded libraries")


def _register() -> int:
    if h5py.version.hdf5_version_tuple[:2] != (1, 14):
        raise OSError(f"HDF5 {h5py.version.hdf5_version}: this driver is built for HDF5 1.14")
    lib = _hdf5_library()
    lib.H5FDregister.restype, lib.H5FDregister.argtypes = _hid, [ctypes.POINTER(_Class)]
    lib.H5FDdriver_query.restype, lib.H5FDdriver_query.argtypes = _herr, [_hid, ctypes.POINTER(ctypes.c_ulong)]
    lib.H5Pset_driver.restype, lib.H5Pset_driver.argtypes = _herr, [_hid, _hid, _ptr]
    sec2 = ctypes.c_ulong(0)
    if lib.H5FDdriver_query(h5py.h5fd.SEC2, ctypes.byref(sec2)) < 0:
        raise OSError("HDF5 does not report the features of its sec2 driver")
    _driver["features"] = sec2.value & ~_NOT_OFFERED
    cls = _Class(version=_CLASS_VERSION, value=_DRIVER_VALUE, name=DRIVER_NAME.encode(), maxaddr=(1 << 63) - 1,
                 fc_degree=1, fl_map=(ctypes.c_int * 7)(*_FL_MAP), **_CALLBACKS)  # fc_degree: H5F_CLOSE_WEAK
    driver_id = lib.H5FDregister(ctypes.byref(cls))  # HDF5 copies the struct
    if driver_id < 0:
        raise OSError("HDF5 refused the driver")
    h5py.register_driver(DRIVER_NAME, lambda plist, **_: lib.H5Pset_driver(plist.id, driver_id, None))
    return driver_id


def available() -> bool:
    """True when files can be written through this driver (registered on the first call)."""
    if "id" not in _driver and "error" not in _driver:
        try:
            _driver["id"] = _register()
        except (OSError, AttributeError, ValueError) as exc:
            _driver["error"] = exc
    return "id" in _driver


@contextmanager
def disk_file(path) -> Iterator[DiskFile]:
    """A DiskFile for `path` (created or emptied), for `h5py.File(path, "w", driver=DRIVER_NAME)` in the block."""
    disk = DiskFile(path)
    _pending[disk.path] = disk
    try:
        yield disk
    finally:
        del _pending[disk.path]
        os.close(disk.fd)
        disk.fd = -1  # should HDF5 still hold the file, its writes fail here (EBADF), never on a reused descriptor
