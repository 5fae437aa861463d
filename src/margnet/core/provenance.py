"""Provenance (code version, config hash) and output files: checked first, atomic, one writer at a time."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import hashlib
import json
import os
import re
import stat
import subprocess
import tempfile
import threading
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path

from margnet import __version__
from margnet.core.config import to_dict
from margnet.core.errors import MargnetError


@lru_cache(maxsize=1)
def code_version() -> str:
    """``<package version>+g<commit>[.dirty]`` when run from a git checkout, else the version."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=here, capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "."],
            cwd=here, capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+g{rev}{'.dirty' if dirty else ''}"


def config_hash(obj) -> str:
    """Short SHA-256 of the canonical JSON of ``obj`` (dict or config dataclass)."""
    d = obj if isinstance(obj, dict) else to_dict(obj)
    s = json.dumps(d, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(s.encode()).hexdigest()[:16]


# ---- outputs: checked before the work, one writer at a time, no temporary file left behind ---------

class OutputError(MargnetError):
    """An output that cannot be written: read-only place, file/directory conflict, another writer.

    ``problem`` is the message without the path.
    """

    def __init__(self, problem: str, path: str | Path):
        self.problem = problem
        super().__init__(problem, path)


class OutputBusyError(OutputError):
    """Another process holds the writer lock of the output."""


#: errno -> the reason shown in one-line errors
_REASONS = {
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.ENOENT: "this file system takes no new files",
    errno.EINVAL: "this file system takes no new files",
    errno.EOPNOTSUPP: "this file system takes no new files",
    errno.ENOTDIR: "not a directory",
    errno.EISDIR: "is a directory",
    errno.ENAMETOOLONG: "name too long",
}


def os_reason(e: OSError) -> str:
    """Short lower-case reason of an OSError for one-line messages (``read-only file system``)."""
    return _REASONS.get(e.errno, (e.strerror or str(e)).lower())


def _existing_dir(d: Path, final: Path) -> Path:
    """The nearest existing ancestor of ``d`` (``d`` itself if it exists); it must be a directory."""
    while True:
        try:
            st = d.stat()
        except (FileNotFoundError, NotADirectoryError):
            d = d.parent
            continue
        except OSError as e:
            raise OutputError(f"cannot use {d} ({os_reason(e)})", final) from None
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{d} is a file, not a directory", final)
        return d


def _probe(d: Path, final: Path) -> None:
    """Create and remove a file in ``d`` (``os.access`` says yes to root on read-only places)."""
    try:
        fd, p = tempfile.mkstemp(prefix=".margnet-probe.", dir=d)
    except OSError as e:
        raise OutputError(f"cannot create files in {d} ({os_reason(e)})", final) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(p)


def check_writable(path: str | Path, kind: str = "file") -> Path:
    """Check, before any work, that ``path`` can be written as a ``kind`` ("file" or "dir").

    A file must be neither a directory nor a special file, and its directory (or the nearest
    existing ancestor, where :func:`atomic_path` creates the missing ones) must take a new file;
    a directory must not be a file and must take a new file. Raises :class:`OutputError`;
    leaves nothing behind.
    """
    if kind not in ("file", "dir"):
        raise ValueError(f"kind must be 'file' or 'dir', got {kind!r}")
    final = Path(path)
    try:
        st = final.stat()
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as e:
        raise OutputError(f"cannot use this path ({os_reason(e)})", final) from None
    if kind == "file":
        if str(path).endswith(os.sep) or (st is not None and stat.S_ISDIR(st.st_mode)):
            raise OutputError("is a directory, expected a file", final)
        if st is not None and not stat.S_ISREG(st.st_mode):
            raise OutputError("is not a regular file (outputs are replaced, not written into)", final)
        _probe(_existing_dir(final.parent, final), final)
    else:
        if st is not None and not stat.S_ISDIR(st.st_mode):
            raise OutputError("is a file, expected a directory", final)
        _probe(_existing_dir(final, final), final)
    return final


@dataclasses.dataclass
class _Claim:
    lock: Path
    fd: int | None = None  # the flock'ed lock file; None before its directory exists, or without flock
    keep: bool = False  # keep the finished file elsewhere if it cannot be put in place
    users: int = 0


_CLAIMS: dict[str, _Claim] = {}
_CLAIMS_LOCK = threading.RLock()


def _key(final: Path) -> str:
    return os.path.join(os.path.realpath(final.parent), final.name)


def _lock(final: Path) -> int | None:
    """Take the writer lock ``.NAME.lock`` of ``final`` (its directory exists); None without flock."""
    lock = final.parent / f".{final.name}.lock"
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise OutputError(f"cannot create files in {lock.parent} ({os_reason(e)})", final) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
            os.close(fd)
            who = f" (pid {pid})" if pid.isdigit() else ""
            raise OutputBusyError(f"another margnet process{who} is writing this file", final) from None
        except OSError:
            os.close(fd)  # a file system without locks: stale temporary files are judged by their pid
            with contextlib.suppress(OSError):
                lock.unlink()
            return None
        # the writer before us may have removed the lock file between our open and our flock
        try:
            st, fst = os.stat(lock), os.fstat(fd)
            if (st.st_ino, st.st_dev) == (fst.st_ino, fst.st_dev):
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _unlock(claim: _Claim) -> None:
    if claim.fd is not None:
        with contextlib.suppress(OSError):
            claim.lock.unlink()  # while still holding it: see the inode check in _lock
        os.close(claim.fd)
        claim.fd = None


def claim_output(path: str | Path, kind: str = "file", keep: bool = False) -> Path:
    """:func:`check_writable`, then hold the writer lock of a file until :func:`release_outputs`.

    The CLI claims its outputs when it parses the command line, so a second process on the same
    output fails at once (``another margnet process (pid N) is writing this file``), not after its
    work. ``keep``: if the finished file cannot be put in place after all, :func:`atomic_path` keeps
    it in the current (else the temporary) directory and the error says where.
    """
    final = check_writable(path, kind)
    if kind != "file":
        return final
    with _CLAIMS_LOCK:
        claim = _CLAIMS.setdefault(_key(final), _Claim(final.parent / f".{final.name}.lock"))
        claim.keep |= keep
        if claim.users == 0:
            claim.users = 1  # held until release_outputs()
            if claim.fd is None and final.parent.is_dir():  # else locked by atomic_path after its mkdir
                try:
                    claim.fd = _lock(final)
                except OutputError:
                    _CLAIMS.pop(_key(final))
                    raise
    return final


def release_outputs() -> None:
    """Release every claim of :func:`claim_output` (the CLI does when a command ends)."""
    with _CLAIMS_LOCK:
        for claim in _CLAIMS.values():
            _unlock(claim)
        _CLAIMS.clear()


def _keep_claimed(final: Path) -> bool:
    with _CLAIMS_LOCK:
        c = _CLAIMS.get(_key(final))
        return c is not None and c.keep


@contextlib.contextmanager
def _writer(final: Path) -> Iterator[_Claim]:
    """Hold ``final``'s writer lock for one write (this process's claim, or a lock of its own)."""
    key = _key(final)
    with _CLAIMS_LOCK:
        claim = _CLAIMS.get(key)
        fresh = claim is None
        if fresh:
            claim = _Claim(final.parent / f".{final.name}.lock")
        if claim.fd is None:
            claim.fd = _lock(final)
        claim.users += 1
        _CLAIMS[key] = claim
    try:
        yield claim
    finally:
        with _CLAIMS_LOCK:
            claim.users -= 1
            if claim.users <= 0:
                _unlock(claim)
                _CLAIMS.pop(key, None)


#: tempfile.mkstemp's random part
_RAND = r"[a-z0-9_]{8}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(path: str | Path, locked: bool = True) -> list[Path]:
    """Remove the temporary siblings ``.NAME.<pid>.<random>.tmp`` of ``path`` left by killed writers.

    Holding the writer lock (``locked``), every sibling but this process's is stale (the pid-less
    ``.NAME.<random>.tmp`` of older versions too); without one (no flock on the file system), those
    whose process no longer exists are. Returns the removed paths.
    """
    final = Path(path)
    pat = re.compile(rf"\.{re.escape(final.name)}\.(?:(\d+)\.)?{_RAND}\.tmp")
    removed = []
    try:
        entries = list(os.scandir(final.parent))
    except OSError:
        return removed
    for e in entries:
        m = pat.fullmatch(e.name)
        if m is None:
            continue
        pid = int(m.group(1)) if m.group(1) else None
        if pid == os.getpid() or not (locked or (pid is not None and not _alive(pid))):
            continue
        with contextlib.suppress(OSError):
            os.unlink(e.path)
            removed.append(Path(e.path))
    return removed


def _new_temp(d: Path, final: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.{os.getpid()}.", suffix=".tmp", dir=d)
    os.close(fd)
    return Path(tmp)


def _make_parent(final: Path) -> None:
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _existing_dir(final.parent, final)  # "X is a file, not a directory" where that is the problem
        raise OutputError(f"cannot create {final.parent} ({os_reason(e)})", final) from None


def _fallback_temp(final: Path) -> Path:
    """Where a kept output goes when its own directory takes no file: the current, else the temp dir."""
    for d in (Path.cwd(), Path(tempfile.gettempdir())):
        with contextlib.suppress(OSError):
            return _new_temp(d, final)
    raise OutputError("cannot create a file beside it, in the current or in the temporary directory", final)


def _keep(tmp: Path, final: Path) -> Path:
    """Give a finished output that cannot go onto ``final`` a visible name beside its temporary file."""
    cand = tmp.parent / final.name
    if os.path.realpath(tmp.parent) == os.path.realpath(final.parent) or cand.exists():
        cand = tmp.parent / f"{final.stem}.kept-{os.getpid()}{final.suffix}"
    os.replace(tmp, cand)
    return cand


class Terminated(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM / SIGHUP: unwinds like Ctrl-C, so every cleanup runs.

    Python drops an exception raised while a garbage-collector or weakref callback runs, so a
    signal arriving there would be lost: the handler also records it (:func:`note_termination`),
    and :func:`atomic_path` and the CLI re-raise it (:func:`raise_if_terminated`) before an
    output is put in place or a command reports success.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_TERMINATION: list[int] = []


def note_termination(signum: int | None) -> None:
    """Record a terminating signal (``None`` clears the record, when a command starts)."""
    _TERMINATION.clear()
    if signum is not None:
        _TERMINATION.append(int(signum))


def raise_if_terminated() -> None:
    """Raise :class:`Terminated` when a terminating signal was recorded."""
    if _TERMINATION:
        raise Terminated(_TERMINATION[0])


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception (KeyboardInterrupt and the CLI's SIGTERM included) the temporary file is
    removed and ``path`` is left untouched, so no half-written output ever carries the final name.
    The write holds ``path``'s writer lock (another process fails with one line, see
    :func:`claim_output`) and first removes what killed writers left (:func:`remove_stale_temps`).
    Failures to create, write or rename raise :class:`OutputError`. An output claimed with ``keep``
    that cannot be put in place is kept in the current (or temporary) directory; the error says where.
    """
    final = Path(path)
    why = None
    with contextlib.ExitStack() as stack:
        try:
            _make_parent(final)
            claim = stack.enter_context(_writer(final))
            remove_stale_temps(final, locked=claim.fd is not None)
            tmp = _new_temp(final.parent, final)
        except OutputBusyError:
            raise
        except (OutputError, OSError) as e:
            if not _keep_claimed(final):
                if isinstance(e, OutputError):
                    raise
                raise OutputError(f"cannot create files in {final.parent} ({os_reason(e)})", final) from None
            why = e.problem if isinstance(e, OutputError) else os_reason(e)
            tmp = _fallback_temp(final)
        # mkstemp creates 0600; give the final file the usual umask-based mode
        umask = os.umask(0)
        os.umask(umask)
        try:
            yield tmp
            raise_if_terminated()  # a termination swallowed on the way (see Terminated) never publishes
            if tmp.exists():
                os.chmod(tmp, 0o666 & ~umask)
            if why is None:
                try:
                    os.replace(tmp, final)
                    return
                except OSError as e:
                    if not _keep_claimed(final):
                        raise OutputError(f"cannot write ({os_reason(e)})", final) from None
                    why = os_reason(e)
            kept = _keep(tmp, final)
            raise OutputError(f"cannot write ({why}); the finished file was kept at {kept}", final)
        except BaseException as e:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            if isinstance(e, OSError) and getattr(e, "filename", None) == str(tmp):
                raise OutputError(f"cannot write ({os_reason(e)})", final) from None
            raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | Path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")
