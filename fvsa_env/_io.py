"""Safe file input and output, shared by the scenario loader, the CLI and the benchmark.

* :func:`read_text` reads only regular files, at most :data:`MAX_INPUT_BYTES`, and names
  the file in every error, a ``FileNotFoundError`` for a missing one, else a ``ValueError``
  (a FIFO would block forever, ``/dev/zero`` never ends, a non-UTF-8 file would otherwise
  raise a ``UnicodeDecodeError`` without its path).
* :func:`atomic_write` writes a temporary file in the target's folder and renames it over
  the target only once everything is written and flushed: a failed write (disk full, a
  killed process) leaves the old file untouched and no partial file behind. It refuses to
  replace anything but a regular file (renaming over ``/dev/full`` would replace the device)
  and, unless told ``overwrite``, a read-only file; it keeps what a rename would lose: a
  symlink is written through, a hard-linked file in place, a replaced file keeps its mode.
* :func:`check_output` checks, before a long run, that a path can be written.
* :func:`printable` escapes control characters for the terminal.
* :func:`read_sidecar` reads a checkpoint's sidecar JSON (``PATH.json``), the record of how
  it was trained and which loader it needs.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import stat
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = [
    "MAX_INPUT_BYTES",
    "atomic_write",
    "check_distinct",
    "check_output",
    "checkpoint_sidecar",
    "printable",
    "read_sidecar",
    "read_text",
    "sidecar_format",
    "save_figure",
    "write_text",
]

#: Largest input file read (bytes): a scenario with the largest allowed agent count and
#: explicit start positions and velocities takes about 15 MB as JSON.
MAX_INPUT_BYTES = 64 * 2**20


def _missing(p: Path, what: str) -> FileNotFoundError:
    """A ``FileNotFoundError`` whose message names ``what`` and the file."""
    return FileNotFoundError(f"{what} {str(p)!r}: no such file")


def read_text(path: str | Path, what: str = "file", limit: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``: a missing one is a ``FileNotFoundError``,
    anything else that cannot be read (a folder, a FIFO, too large, not UTF-8) a
    ``ValueError``, each naming the file."""
    p = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; the fstat below rejects it.
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise _missing(p, what) from None
    except OSError as e:
        raise ValueError(f"{what} {str(p)!r}: cannot open: {e.strerror or e}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise ValueError(f"{what} {str(p)!r}: not a regular file")
    with os.fdopen(fd, "rb") as f:
        if st.st_size > limit:
            raise ValueError(
                f"{what} {str(p)!r}: {st.st_size} bytes is larger than the limit of {limit} bytes"
            )
        try:
            data = f.read(limit + 1)
        except OSError as e:
            raise ValueError(f"{what} {str(p)!r}: cannot read: {e.strerror or e}") from None
    if len(data) > limit:
        raise ValueError(f"{what} {str(p)!r}: larger than the limit of {limit} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(
            f"{what} {str(p)!r}: not UTF-8 text (byte {e.start}: {e.reason})"
        ) from None


#: How a refusal says to go past it: the keyword of the Python functions (the command line
#: says ``--overwrite``, see :func:`check_output`).
OVERWRITE_HINT = "overwrite=True"


def _check_target(
    p: Path, overwrite: bool = False, hint: str = OVERWRITE_HINT, symlinks: bool = True
) -> None:
    """Refuse to write ``p`` if it is not a regular file (a folder, a device: always), or,
    unless ``overwrite``, if it is marked read-only, and, with ``symlinks=False`` (the
    command line's outputs), a symbolic link (its file may be anywhere). A file with other
    names (hard links) is never refused: :func:`atomic_write` writes it in place."""
    try:
        st = os.stat(p)
    except FileNotFoundError:
        if os.path.islink(p) and not symlinks and not overwrite:
            # a dangling link: writing would create the file it names
            raise FileExistsError(
                f"cannot write {str(p)!r}: it is a symbolic link to {os.readlink(p)!r}, "
                f"which does not exist; pass {hint} to write the file it names"
            ) from None
        return
    except OSError as e:
        raise OSError(e.errno, f"cannot write {str(p)!r}: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(f"cannot write {str(p)!r}: it is a directory")
    if not stat.S_ISREG(st.st_mode):
        raise OSError(f"cannot write {str(p)!r}: not a regular file")
    if overwrite:
        return
    if not symlinks and os.path.islink(p):
        raise FileExistsError(
            f"cannot write {str(p)!r}: it is a symbolic link (to {os.readlink(p)!r}); pass "
            f"{hint} to write through it to the file it names"
        )
    if not st.st_mode & 0o222:  # marked read-only (even for a user who may write it)
        raise PermissionError(
            errno.EACCES,
            f"cannot write {str(p)!r}: the file is read-only; pass {hint} to replace it",
        )


def _temp_prefix(p: Path) -> str:
    """The name of a temporary file for ``p`` starts with this: the writer's process id is in
    it, so a later write can tell the temporaries of a killed process from live ones."""
    return f".{p.name}.{os.getpid()}."


def _remove_stale_temps(p: Path) -> None:
    """Remove the temporaries next to ``p`` (``.NAME.PID.XXXX.tmp`` / ``.check``) that a
    process which no longer runs left behind (killed mid-write: SIGKILL runs no cleanup)."""
    head = f".{p.name}."
    try:
        names = os.listdir(p.parent)
    except OSError:
        return
    for name in names:
        if not (name.startswith(head) and name.endswith((".tmp", ".check"))):
            continue
        pid = name[len(head) :].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            os.unlink(p.parent / name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process, or a number that is no pid: leave it
    return True


def check_output(path: str | Path, what: str = "output", overwrite: bool = False) -> Path:
    """Check that ``path`` can be written (creating its folder), before any work is done.

    Raises ``ValueError`` naming ``what`` and the path. A temporary file is created and
    removed in the target's folder, so permission problems show up now, not after a run.
    A read-only file and a symlink are refused unless ``overwrite`` (the message says
    ``--overwrite``: this is the command line's check; :func:`atomic_write` refuses the
    first and writes through the second).
    """
    p = Path(path)
    try:
        _check_target(p, overwrite, "--overwrite", symlinks=False)
        if overwrite and os.path.islink(p):
            p = Path(os.path.realpath(p))
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=_temp_prefix(p), suffix=".check")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise ValueError(f"{what} {str(p)!r}: cannot write there ({e.strerror or e})") from None
    return p


def check_distinct(
    outputs: Sequence[tuple[str, str | Path]], inputs: Sequence[tuple[str, str | Path]] = ()
) -> None:
    """Refuse, before any work, an output that is an input or another output.

    ``outputs`` and ``inputs`` are (flag, path) pairs, the paths the final names written or
    read. Two paths are the same file when they resolve to the same path or, where both
    exist, are the same file (a hard link or a symlink). Raises ``ValueError`` naming both
    flags and the path.
    """

    def same(a: Path, b: Path) -> bool:
        try:
            if a.exists() and b.exists():
                return os.path.samefile(a, b)
        except OSError:
            pass
        return a.resolve() == b.resolve()

    seen: list[tuple[str, Path]] = [(f, Path(q)) for f, q in inputs]
    for flag, path in outputs:
        p = Path(path)
        for other, q in seen:
            if same(p, q):
                raise ValueError(
                    f"{flag} {str(p)!r}: is also {other}; give every output a file of its own"
                )
        seen.append((flag, p))


@contextlib.contextmanager
def atomic_write(
    path: str | Path, mode: str = "w", overwrite: bool = False, **open_kwargs: Any
) -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success rename it over ``path``.

    ``mode`` is ``"w"`` (text, UTF-8 unless ``encoding`` is given) or ``"wb"``. On any
    exception the temporary file is removed and ``path`` is left as it was; an ``OSError``
    (a full disk, say) is raised naming ``path``. A replaced file keeps its permissions.

    Nothing a rename would lose is lost: a symlink is written through (the file it names
    is replaced, the link stays); a file with other names (hard links, ``st_nlink > 1``) is
    written in place, so every name sees the new content (which is complete in the
    temporary file first; a failure while it is copied in leaves the file part-written). A
    file marked read-only is refused (``PermissionError`` naming it) unless ``overwrite``:
    then it is replaced, and read-only again.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: must be 'w' or 'wb', got {mode!r}")
    # through a symlink to the file it names: the link stays a link
    p = Path(os.path.realpath(path)) if os.path.islink(path) else Path(path)
    _check_target(p, overwrite)
    p.parent.mkdir(parents=True, exist_ok=True)
    try:
        st: os.stat_result | None = os.stat(p)
    except FileNotFoundError:
        st = None
    perm = None if st is None else stat.S_IMODE(st.st_mode)  # a replaced file keeps them
    in_place = st is not None and st.st_nlink > 1  # hard links: every name sees the new text
    _remove_stale_temps(p)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=_temp_prefix(p), suffix=".tmp")
    try:
        if mode == "w":
            open_kwargs.setdefault("encoding", "utf-8")
        with os.fdopen(fd, mode, **open_kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        if in_place:
            _copy_in_place(tmp, p, perm or 0)
            os.unlink(tmp)
            return
        # mkstemp creates the file 0600; give it the replaced file's permissions, or those a
        # plain open would give a new one.
        if perm is None:
            umask = os.umask(0)
            os.umask(umask)
            perm = 0o666 & ~umask
        os.chmod(tmp, perm)
        os.replace(tmp, p)
    except OSError as e:  # a full disk, a quota, an I/O error: name the file being written
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if str(p) in str(e):
            raise
        raise OSError(e.errno, f"cannot write {str(p)!r}: {e.strerror or e}") from e
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _copy_in_place(src: str, dst: Path, perm: int) -> None:
    """Copy the file ``src`` over the content of ``dst`` (same inode: its hard links see it),
    through a read-only mode if need be (restored after)."""
    writable = perm & stat.S_IWUSR
    if not writable:
        os.chmod(dst, perm | stat.S_IWUSR)
    try:
        with open(src, "rb") as fin, open(dst, "r+b") as fout:
            while chunk := fin.read(1 << 20):
                fout.write(chunk)
            fout.truncate()
            fout.flush()
            os.fsync(fout.fileno())
    finally:
        if not writable:
            os.chmod(dst, perm)


def write_text(path: str | Path, text: str, overwrite: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (``overwrite``: see :func:`atomic_write`)."""
    with atomic_write(path, "w", overwrite=overwrite) as f:
        f.write(text)


def printable(text: str, keep_newlines: bool = False) -> str:
    """``text`` with every non-printable character (escape sequences, newlines unless
    ``keep_newlines``, …) written as a Python escape, so that it cannot drive the terminal."""
    if text.isprintable():
        return text
    return "".join(
        c if c.isprintable() or (keep_newlines and c == "\n") else repr(c)[1:-1] for c in text
    )


def save_figure(fig: Any, path: str | Path, overwrite: bool = False, **savefig_kwargs: Any) -> Path:
    """``fig.savefig`` into ``path`` atomically (the format from the suffix, PNG if none;
    ``overwrite``: see :func:`atomic_write`)."""
    p = Path(path)
    fmt = p.suffix[1:].lower() or "png"
    with atomic_write(p, "wb", overwrite=overwrite) as f:
        fig.savefig(f, format=fmt, **savefig_kwargs)
    return p


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """The sidecar JSON of checkpoint ``path`` (``{}`` if it has none)."""
    side = Path(path).with_suffix(".json")
    if not side.exists():
        return {}
    try:
        meta = json.loads(read_text(side, "policy sidecar"))
    except json.JSONDecodeError as e:
        raise ValueError(f"learned={path}: sidecar {side}: invalid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"learned={path}: sidecar {side}: expected a JSON object")
    return meta


def sidecar_format(path: str | Path) -> str | None:
    """The ``format`` of checkpoint ``path``'s sidecar ``.json`` (None without a readable
    one): which loader a checkpoint needs."""
    try:
        return read_sidecar(path).get("format")
    except (OSError, ValueError):
        return None


def checkpoint_sidecar(path: str | Path, fmt: str, what: str) -> dict[str, Any]:
    """The sidecar of checkpoint ``path``, which must be of format ``fmt`` (else a
    ``ValueError``: not a ``what`` checkpoint)."""
    meta = read_sidecar(path)
    if meta.get("format") != fmt:
        raise ValueError(
            f"{Path(path)}: not a {what} checkpoint (sidecar format {meta.get('format')})"
        )
    return meta
