"""Reading the small files the models take from their users: vehicle files and wind tables.

A file named by a user (or by an FMU parameter a host sets) may be anything: a device such
as /dev/zero that never ends, a named pipe that blocks whoever opens it, a file far larger
than any real description. `read_small_file` reads only regular files and at most a
caller-chosen number of bytes, and every refusal names the file and what was expected.

The file is opened without blocking (a pipe swapped in after a check cannot hang the
caller) and checked on the open descriptor, so what is checked is what is read.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

from .compiled import first_holding
from .errors import ModelInputError

KIB = 1024
MIB = 1024 * KIB

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a named pipe"),
          (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    return next((text for test, text in _KINDS if test(mode)), "not a regular file")


def read_small_file(path, what: str, max_bytes: int, error=ModelInputError) -> bytes:
    """The bytes of the regular file `path`, at most `max_bytes` of them.

    Raises `error` (an exception class taking a message) naming `what` and the file when it
    does not exist or cannot be read, is not a regular file (a device, a pipe, a directory)
    or is larger than `max_bytes` (checked on the size and again on what is read, so a file
    that grows while it is read is refused too).
    """
    p = Path(path)
    name = f"{what} {str(p)!r}"
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except FileNotFoundError:
        raise error(f"{name} cannot be read: the file does not exist") from None
    except OSError as exc:
        raise error(f"{name} cannot be read: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{name} is {_kind(info.st_mode)}; expected a regular file")
        if info.st_size > max_bytes:
            raise error(f"{name} has {info.st_size} bytes; expected at most {max_bytes} bytes "
                        f"({max_bytes // KIB} KiB)")
        chunks, total = [], 0
        while total <= max_bytes:
            chunk = os.read(fd, max_bytes + 1 - total)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:
            raise error(f"{name} grew beyond {max_bytes} bytes while it was read; expected at most "
                        f"{max_bytes} bytes ({max_bytes // KIB} KiB)")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{name} cannot be read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def read_small_text(path, what: str, max_bytes: int, error=ModelInputError, encoding: str = "utf-8") -> str:
    """`read_small_file` decoded; text that is not `encoding` is refused naming the file."""
    data = read_small_file(path, what, max_bytes, error)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{what} {str(path)!r} is not {encoding.upper().replace('-SIG', '')} text "
                    f"(byte {exc.start})") from None


def package_file(package: str, *parts: str) -> Path:
    """A file of the package `package` (its path inside the package's folder, `parts`), from the
    first folder on the package's search path that holds it. The FMUs of one build share their
    package, each adding its own copy's folder to that path (fmus/build.py); a host may have
    deleted the folder of the FMU that loaded it first. Where no folder holds the file, its path
    in the first one (for the reader's message)."""
    folders = list(getattr(sys.modules.get(package), "__path__", None) or ())
    found = first_holding(folders, *parts)
    return found if found is not None else Path(folders[0] if folders else ".", *parts)
