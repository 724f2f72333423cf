"""Checks of the commands' arguments, made before any work: each failure is a `UsageError`
naming the flag and what was expected."""

import os
import pathlib
from collections.abc import Iterable


class UsageError(ValueError):
    """A bad command-line argument: `str(error)` is `"<flag>: <what was expected>"`.

    The `xrayjax` command prints it as one line and exits with status 2.
    """

    def __init__(self, flag: str, expected: str):
        super().__init__(f"{flag}: {expected}")
        self.flag = flag
        self.expected = expected


def _path(text: str | os.PathLike, flag: str) -> pathlib.Path:
    if not str(text).strip():
        raise UsageError(flag, "expected a path, got an empty string")
    return pathlib.Path(text)


def input_file(text: str | os.PathLike, flag: str) -> pathlib.Path:
    """`text` as the path of an existing, readable file."""
    path = _path(text, flag)
    if not path.exists():
        raise UsageError(flag, f"{str(path)!r} does not exist")
    if not path.is_file():
        raise UsageError(flag, f"{str(path)!r} is not a file")
    if not os.access(path, os.R_OK):
        raise UsageError(flag, f"{str(path)!r} is not readable (permissions)")
    return path


def input_folder(text: str | os.PathLike, flag: str) -> pathlib.Path:
    """`text` as the path of an existing, readable folder."""
    path = _path(text, flag)
    if not path.exists():
        raise UsageError(flag, f"{str(path)!r} does not exist")
    if not path.is_dir():
        raise UsageError(flag, f"{str(path)!r} is not a folder")
    if not os.access(path, os.R_OK | os.X_OK):
        raise UsageError(flag, f"{str(path)!r} is not readable (permissions)")
    return path


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether the paths `a` and `b` name the same file (one file through two names, links
    included, when both exist)."""
    a, b = pathlib.Path(a), pathlib.Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _writable_folder(folder: pathlib.Path, flag: str, of: str) -> None:
    if folder.exists() and not folder.is_dir():
        raise UsageError(flag, f"{str(folder)!r} (the folder of {of}) is not a folder")
    if not folder.is_dir():
        raise UsageError(flag, f"the folder {str(folder)!r} of {of} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(flag, f"the folder {str(folder)!r} of {of} is not writable")


def output_file(
    text: str | os.PathLike,
    flag: str,
    inputs: Iterable[str | os.PathLike] = (),
    suffixes: tuple[str, ...] | None = None,
) -> pathlib.Path:
    """`text` as a file to write: not a folder, in an existing writable folder, ending in
    one of `suffixes` (when given), and not one of the `inputs`."""
    path = _path(text, flag)
    if path.is_dir():
        raise UsageError(flag, f"{str(path)!r} is a folder; expected a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise UsageError(
            flag,
            f"expected a file name ending in {', '.join(suffixes)}, got {str(path)!r}",
        )
    _writable_folder(path.parent, flag, repr(str(path)))
    if path.exists() and not os.access(path, os.W_OK):
        raise UsageError(flag, f"{str(path)!r} exists and is not writable")
    for source in inputs:
        if same_file(path, source):
            raise UsageError(
                flag, f"{str(path)!r} is an input of this command; choose another file"
            )
    return path


def output_folder(
    text: str | os.PathLike, flag: str, files: Iterable[str] = (), inputs: Iterable = ()
) -> pathlib.Path:
    """`text` as a folder to write into: an existing writable folder, or one that can be
    made (its nearest existing parent is a writable folder); none of its `files` may be
    one of the `inputs`."""
    path = _path(text, flag)
    if path.exists() and not path.is_dir():
        raise UsageError(flag, f"{str(path)!r} exists and is not a folder")
    if path.is_dir():
        _writable_folder(path, flag, "the output")
    else:
        parent = path.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise UsageError(flag, f"{str(parent)!r} is not a folder; cannot make {str(path)!r}")
        _writable_folder(parent, flag, repr(str(path)))
    inputs = list(inputs)
    for name in files:
        for source in inputs:
            if same_file(path / name, source):
                raise UsageError(
                    flag,
                    f"{str(path / name)!r} would be written, but it is an input of this "
                    "command; choose another folder",
                )
    return path


def _size(n_bytes: int | float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n_bytes < 1000 or unit == "TB":
            return f"{n_bytes:.0f} {unit}" if unit == "bytes" else f"{n_bytes:.1f} {unit}"
        n_bytes /= 1000
    raise AssertionError  # unreachable


def enough_space(folder: str | os.PathLike, needed: int, flag: str, what: str) -> None:
    """A `UsageError` naming `flag` unless the file system of `folder` (or of its nearest
    existing parent) has `needed` bytes free for `what`."""
    import shutil

    place = pathlib.Path(folder)
    while not place.exists() and place != place.parent:
        place = place.parent
    free = shutil.disk_usage(place).free
    if needed > free:
        raise UsageError(
            flag,
            f"{what} needs up to {_size(needed)} but {str(place)!r} has {_size(free)} free; "
            "give fewer or free some space",
        )


def image_argument(text: str | os.PathLike, flag: str, *, keep_16bit: bool = False):
    """The image file `text` decoded by `xrayjax.data.read_image` (completely, or an error
    naming `flag`)."""
    from xrayjax.data import read_image

    path = input_file(text, flag)
    try:
        return read_image(path, keep_16bit=keep_16bit)
    except ValueError as error:
        raise UsageError(flag, str(error)) from None
