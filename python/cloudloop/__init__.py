"""cloudloop: bake, inspect and play `.cloudloop` packages from Python.

Dynamic clouds as video textures (Eguchi, Dobashi & Yamamoto): a package holds n quantized
density frames, their sun attenuation, and a table of random leaps; a player turns it into an
endless, seeded, reproducible stream of frames. This module is a thin binding of the Rust
libraries the command-line tools use, so results are the CLI's.

    import cloudloop
    summary = cloudloop.bake("frames/", "clouds.cloudloop", extinction=1.5)
    pkg = cloudloop.open("clouds.cloudloop")
    for frame in pkg.player(seed=7):
        upload(frame.raw_density, frame.raw_attenuation)   # uint8/uint16 (nz, ny, nx)

Errors are `cloudloop.Error` (a ValueError) whose message names the file; failures of the
operating system are `cloudloop.FileError`, both an `Error` and an `OSError`.
"""

from ._cloudloop import Error, FileError, Frame, Package, Player, __version__, bake, open

__all__ = ["Error", "FileError", "Frame", "Package", "Player", "bake", "open", "__version__"]
