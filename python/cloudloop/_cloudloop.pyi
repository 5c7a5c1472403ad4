"""Type stubs of the native module (src/*.rs)."""

import os
from typing import Any, Dict, Iterator, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

StrPath = Union[str, "os.PathLike[str]"]

class Error(ValueError):
    """Any cloudloop failure; the message names the file."""

class FileError(Error, OSError):
    """The operating system refused an operation on a file (errno set where known)."""

def bake(
    inputs: Union[StrPath, Sequence[StrPath]],
    out: StrPath,
    *,
    sun: Optional[Tuple[float, float, float]] = None,
    extinction: Optional[float] = None,
    interval: Optional[int] = None,
    sigma: Optional[float] = None,
    codec: Optional[Literal["zstd", "raw"]] = None,
    bits: Optional[Literal[8, 16]] = None,
    grid: Optional[str] = None,
    skylight: Optional[int] = None,
    attenuation_bits: Optional[Literal[8, 16]] = None,
) -> Dict[str, Any]:
    """Bake frames (files, folders, glob patterns) into `out`; returns the `--json` summary."""

def open(path: StrPath, *, mode: Literal["map", "read"] = "map") -> Package:
    """Open and validate a package (memory-mapped, or read whole into memory)."""

class Package:
    @property
    def info(self) -> Dict[str, Any]:
        """The `cloudloop-play inspect --json` report."""
    @property
    def frames(self) -> int: ...
    @property
    def dims(self) -> Tuple[int, int, int]:
        """(nx, ny, nz); frame arrays have shape (nz, ny, nx)."""
    @property
    def path(self) -> str: ...
    def distances(self) -> npt.NDArray[np.float64]:
        """D (eq. 1), shape (n, n)."""
    def transitions(self) -> Dict[str, Any]:
        """As `cloudloop-play export --transitions`: frames, interval, reachable_frames,
        in_component, rows [{targets, probs}]."""
    def frame(
        self, i: int, channel: Literal["density", "attenuation", "skylight"] = "density"
    ) -> npt.NDArray[np.float32]:
        """Source frame i dequantized, shape (nz, ny, nx)."""
    def verify(self) -> Dict[str, int]:
        """Check every checksum; raises Error on damage."""
    def player(
        self,
        seed: int = 0,
        start: int = 0,
        blend: Literal["linear", "exact"] = "linear",
        threads: int = 0,
    ) -> Player: ...

class Player:
    def __iter__(self) -> Iterator[Frame]: ...
    def __next__(self) -> Frame: ...

class Frame:
    @property
    def index(self) -> int: ...
    @property
    def a(self) -> int: ...
    @property
    def b(self) -> Optional[int]: ...
    @property
    def w(self) -> float: ...
    @property
    def mapped(self) -> bool:
        """Whether raw_density/raw_attenuation are views of the package's memory map."""
    @property
    def density(self) -> npt.NDArray[np.float32]: ...
    @property
    def attenuation(self) -> npt.NDArray[np.float32]: ...
    @property
    def raw_density(self) -> Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]:
        """Read-only, zero-copy (nz, ny, nx) view; valid as long as the array lives."""
    @property
    def raw_attenuation(self) -> Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]: ...
    @property
    def skylight(self) -> Optional[npt.NDArray[np.float32]]:
        """Sky visibility S (packages baked with skylight=N), else None."""
    @property
    def raw_skylight(
        self,
    ) -> Optional[Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]]: ...
    @property
    def scales(self) -> Tuple[float, float]: ...
