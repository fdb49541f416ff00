"""Writing outputs so that a reader never sees half of them and no one's files are lost.

* :func:`atomic_write`: one file, written under a hidden temporary name beside
  it and renamed into place (results, figures, the report all go through it).
* :func:`prepare_output` / :func:`commit_output` / :func:`discard_output`: a
  whole output folder staged in a hidden ``.NAME.partial-PID-XXXX`` folder and
  moved in at once, so that a failed or interrupted command leaves nothing
  behind. Around them:

  - a lock (``.NAME.lock``, ``flock``: released by the kernel when the
    process dies, even by SIGKILL) makes a second command into the same
    folder fail at once with :class:`BusyOutput`;
  - an existing non-empty folder is refused unless ``overwrite``; then only
    files coopmanip wrote there are replaced or removed: the folder's
    manifest (``.coopmanip-manifest.json``, the relative paths of every file
    the last command wrote) says which; anything else (a user's own file,
    e.g. under ``figures/``) is kept;
  - staging folders of killed commands (their PID is no longer running) are
    *stale*: :func:`stale_partials` names them, ``overwrite`` and
    :func:`clean_output` remove them.

A new folder is moved in with one ``rename``; into an existing folder each
file is renamed into place (each file atomic; the manifest is written before
and after, so an interrupted commit never makes a written file look like a
user's).

A single output file (``animate -o run.gif``, ``export-mjcf -o scene.xml``, ``tune --out
tuned.toml``) is claimed with :func:`claim_file`: the same lock, the same refusals (a folder
in its place, a missing or unwritable folder, an existing file without ``overwrite``), all
before any work, then written with :func:`atomic_write`.

Names that go into file names (a scenario's ``name``, a mesh's) pass :func:`safe_name`, and
:func:`inside` refuses a path that would leave its folder. Output locks are never inherited:
their descriptors are closed in every forked child (``os.register_at_fork``), so a worker
process cannot keep a folder locked after its parent died, and a lock whose recorded owner is
dead is stale (taken over, with a warning). :func:`environment_fault` turns the operating
system's refusals (a full disk, a read-only folder, ...) into one line naming the path.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import re
import shutil
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError

__all__ = [
    "BadInput",
    "BusyOutput",
    "MANIFEST",
    "Staging",
    "safe_name",
    "inside",
    "claim_file",
    "claim_folder",
    "FolderClaim",
    "environment_fault",
    "named_os_error",
    "ENVIRONMENT_ERRNOS",
    "atomic_write",
    "prepare_output",
    "commit_output",
    "discard_output",
    "stale_partials",
    "clean_output",
]

log = logging.getLogger(__name__)

#: The file in an output folder listing what coopmanip wrote there (relative paths).
MANIFEST = ".coopmanip-manifest.json"


class BadInput(InputError):
    """A bad output folder or command-line value (an :class:`~coopmanip.errors.InputError`)."""


class BusyOutput(BadInput):
    """Another coopmanip process holds the output folder's lock."""


#: The most UTF-8 bytes of a name put into a file name by :func:`safe_name`: a scenario's name
#: then leaves room for a figure's suffix (``_internal_wrench.png``) in the 255 bytes of a file
#: name; a whole file name's stem may have up to 200 (``max_bytes``).
NAME_BYTES = 64
_UNSAFE = re.compile(r"[^\w.+-]")


def safe_name(name: str, fallback: str = "run", max_bytes: int = NAME_BYTES) -> str:
    """``name`` made fit for a file name inside one folder: every character but letters, digits
    and ``. _ + -`` (path separators, NUL and other control characters, spaces) becomes ``_``,
    leading dots, dashes and underscores are dropped (no hidden file, no ``..``, no option),
    at most ``max_bytes`` bytes of UTF-8; ``fallback`` when nothing is left.
    ``"../../escaped"`` -> ``"escaped"``, ``"/tmp/x"`` -> ``"tmp_x"``."""
    s = _UNSAFE.sub("_", str(name)).lstrip("._-")
    s = s.encode("utf-8")[:max_bytes].decode("utf-8", errors="ignore").rstrip(".")
    return s or fallback


def inside(root: str | os.PathLike, path: str | os.PathLike) -> Path:
    """``path`` (absolute, or relative to ``root``) if it resolves inside the folder ``root``;
    else ValueError (a programming error: every name was made safe before)."""
    root_r = Path(os.path.realpath(root))
    p = Path(os.path.realpath(Path(root) / path))
    if p != root_r and root_r not in p.parents:
        raise ValueError(f"{path} would be written outside {root}")
    return p


#: The operating system's refusals that are the environment's doing, not coopmanip's:
#: errno -> what to do about it (:func:`environment_fault`).
ENVIRONMENT_ERRNOS = {
    errno.ENOSPC: "free some space or write elsewhere",
    errno.EDQUOT: "your disk quota is used up; free some space or write elsewhere",
    errno.EFBIG: "the file outgrew the size this process may write (ulimit -f); raise it or write less",
    errno.EROFS: "the filesystem is read-only; choose a folder on a writable one",
    errno.EACCES: "permission denied; choose a path you can write to (or read, for an input)",
    errno.EPERM: "operation not permitted; choose another path",
    errno.EISDIR: "it is a folder; give a file name",
    errno.ENOTDIR: "a part of the path is a file, not a folder; check the path",
    errno.ENOENT: "no such file or folder; check the path",
    errno.ENAMETOOLONG: "the name is too long for the filesystem; choose a shorter one",
    errno.ELOOP: "too many symbolic links; check the path",
    errno.EMFILE: "too many open files; raise the limit (ulimit -n)",
    errno.EIO: "an input/output error of the device; check the disk",
}
_ERRNO_IN_TEXT = re.compile(r"errno\s*=?\s*(\d+)", re.IGNORECASE)


def _errno(e: OSError) -> int | None:
    if e.errno is not None:
        return e.errno
    m = _ERRNO_IN_TEXT.search(str(e))
    return int(m.group(1)) if m else None


def named_os_error(e: OSError, path: str | os.PathLike) -> OSError:
    """``e`` as an :class:`OSError` with its errno (read from the text when a library put it only
    there) and ``path`` as the file it concerns."""
    code = _errno(e)
    if code is None:
        return e
    return OSError(code, os.strerror(code), os.fspath(path))


_STAGED = re.compile(r"(^|/)\.([^/]+)\.partial-\d+-[0-9a-f]{8}(?=/|$)")
_TMP = re.compile(r"(^|/)\.([^/]+)\.\d+\.[0-9a-f]{8}\.tmp$")


def _final_name(path: str) -> str:
    """The path a user knows for a file being staged: ``DIR/.out.partial-PID-X/results.h5`` ->
    ``DIR/out/results.h5`` (also when staged inside ``out`` itself), ``.f.PID.X.tmp`` -> ``f``."""
    path = _TMP.sub(r"\1\2", path)
    m = _STAGED.search(path)
    if m:
        head = path[: m.start()]
        name = m.group(2)
        inner = head.endswith("/" + name) or head == name
        path = (head if inner else head + m.group(1) + name) + path[m.end() :]
    return path


def environment_fault(e: BaseException) -> str | None:
    """One line for an :class:`OSError` that is an environment fault (:data:`ENVIRONMENT_ERRNOS`):
    the path, the cause and what to do; None for anything else (a bug). h5py and pyarrow raise
    ``OSError`` with the errno only in their text (``errno = 28``): it is read from there."""
    if not isinstance(e, OSError):
        return None
    code = _errno(e)
    if code not in ENVIRONMENT_ERRNOS:
        return None
    path = e.filename if e.filename is not None else None
    if path is None:
        m = re.search(r"name = '([^']*)'", str(e))
        path = m.group(1) if m else None
    where = f"{_final_name(os.fsdecode(path))}: " if path is not None else ""
    return f"{where}{os.strerror(code)} ({errno.errorcode.get(code, code)}); {ENVIRONMENT_ERRNOS[code]}"


@contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``.

    The caller writes the whole file to the yielded path (any writer: h5py,
    matplotlib, ``open``). On an exception the temporary file is removed and
    ``path`` is untouched; ``os.replace`` makes the switch atomic on one
    filesystem, which the hidden name in the same folder guarantees.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except Exception as e:
        # A write's error names no file (or the temporary one); a writer may also fail while
        # cleaning up after it (matplotlib's PDF writer: AttributeError with the OSError as context).
        os_err = _write_error(e)
        if os_err is not None and (os_err.filename is None or os.fspath(os_err.filename) == os.fspath(tmp)):
            raise named_os_error(os_err, path) from None
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_error(e: BaseException) -> OSError | None:
    """The first :class:`OSError` in ``e``'s chain of causes (``e`` included), or None."""
    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, OSError):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


# --- where things go ---------------------------------------------------------------------


def _abs(out: str | os.PathLike) -> Path:
    return Path(os.path.abspath(out))


def _home(out: Path) -> Path:
    """Where ``out``'s lock and staging folders live: ``out`` itself when it is a folder,
    else its nearest existing ancestor (nothing is created under the final name before
    the commit)."""
    if out.is_dir():
        return out
    anchor = out.parent
    while not anchor.exists():
        anchor = anchor.parent
    return anchor


def _partial_re(name: str) -> re.Pattern:
    return re.compile(rf"^\.{re.escape(name)}\.partial-(?:(\d+)-)?")


def _own_entry(name: str, entry: str) -> bool:
    """A lock or staging entry of the output folder called ``name`` (not its content)."""
    return entry == f".{name}.lock" or _partial_re(name).match(entry) is not None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def stale_partials(out: str | os.PathLike) -> list[Path]:
    """Staging folders of ``out`` left by commands that were killed (their PID is not running).

    Looked for in ``out`` (when it is a folder) and in its nearest existing
    ancestor, the two places :func:`prepare_output` puts them. A staging
    folder without a PID in its name (older versions) counts as stale.
    """
    out = _abs(out)
    pat = _partial_re(out.name)
    places = {_home(out)}
    if out.is_dir():
        places.add(out.parent)
    found = []
    for place in sorted(places):
        try:
            entries = list(place.iterdir())
        except OSError:
            continue
        for p in entries:
            m = pat.match(p.name)
            if m and p.is_dir() and not (m.group(1) and _pid_alive(int(m.group(1)))):
                found.append(p)
    return sorted(found)


# --- the lock ------------------------------------------------------------------------------


#: Descriptors of the output locks this process holds: closed in every forked child.
_HELD_LOCKS: set[int] = set()


def _close_inherited_locks() -> None:
    """In a forked child: close the copies of the parent's lock descriptors. A ``flock`` lives as
    long as any descriptor of it: a pool worker that kept one would hold the parent's folder
    locked after the parent died (SIGKILL). The parent's own lock is not affected."""
    for fd in list(_HELD_LOCKS):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_close_inherited_locks)


class _Lock:
    """An exclusive, non-blocking ``flock`` on ``path``; the file holds the owner's PID.

    Released (and the file unlinked) by :meth:`release`, or by the kernel when
    the process dies; a leftover file is then merely unlocked. After locking,
    the file is checked to be still the one at ``path`` (another process may
    have unlinked it between our open and our lock). The descriptor is never
    inherited (``O_CLOEXEC``, and closed in forked children). A lock held although
    the PID it names is dead (a process that inherited it from a killed command,
    before it was closed in children) is *stale*: its file is unlinked and a new
    one locked, so a leftover process cannot block the folder.
    """

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None
        self.took_over: str | None = None  # the dead owner's PID when a stale lock was taken over

    def acquire(self, what: str) -> None:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES) and self._stale(fd, owner):
                    os.close(fd)
                    continue
                os.close(fd)
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise BusyOutput(
                        f"{what}: another coopmanip command (pid {owner}) is writing there; "
                        "wait for it to finish or choose another folder"
                    ) from None
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        _HELD_LOCKS.add(fd)

    def _stale(self, fd: int, owner: str) -> bool:
        """Whether the held lock on ``fd`` is stale (its owner ``owner``, a PID, is dead); then
        its file is unlinked (if it is still the one at ``path``) for :meth:`acquire` to retry."""
        if not owner.isdigit() or _pid_alive(int(owner)):
            return False
        try:
            if not os.path.samestat(os.fstat(fd), os.stat(self.path)):
                return True  # replaced meanwhile: retry with the new file
            self.path.unlink()
        except FileNotFoundError:
            return True
        log.warning(
            "%s: the lock of pid %s (no longer running) was still held by a process it left behind; taken over",
            self.path,
            owner,
        )
        self.took_over = owner
        return True

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        _HELD_LOCKS.discard(self.fd)
        os.close(self.fd)
        self.fd = None


# --- staging and committing ----------------------------------------------------------------


@dataclass
class Staging:
    """A staged output: ``path`` is written to, then :func:`commit_output` moves it to ``out``.

    ``stale`` lists stale staging folders found (and, with ``overwrite``,
    removed); ``replaced_foreign`` lists files at ``out`` that the manifest did
    not list but that a new file of the same name replaced (filled by the commit).
    """

    out: Path
    path: Path
    overwrite: bool
    lock: _Lock
    stale: list[Path] = field(default_factory=list)
    replaced_foreign: list[Path] = field(default_factory=list)


def _writable(anchor: Path) -> bool:
    return anchor.is_dir() and os.access(anchor, os.W_OK | os.X_OK)


def _not_writable(what: str, home: Path) -> BadInput:
    """The refusal of an output under ``home``, saying why (read-only filesystem, permissions)."""
    try:
        ro = bool(os.statvfs(home).f_flag & os.ST_RDONLY)
    except OSError:
        ro = False
    why = "is on a read-only filesystem" if ro else "is not a writable folder (permissions)"
    return BadInput(f"{what}: {home} {why}; choose a folder you can write to")


def _locked_folder(out: str | os.PathLike, option: str) -> tuple[Path, str, Path, _Lock]:
    """``(absolute out, "OPTION out" for messages, where its lock lives, the acquired lock)``;
    :class:`BadInput` for a file at ``out`` or an unwritable place, :class:`BusyOutput` when held."""
    shown = Path(out)
    out = _abs(out)
    what = f"{option} {shown}"
    if out.exists() and not out.is_dir():
        raise BadInput(f"{what}: exists and is not a folder; give a folder path")
    home = _home(out)
    if not _writable(home):
        raise _not_writable(what, home)
    lock = _Lock(home / f".{out.name}.lock")
    try:
        lock.acquire(what)
    except OSError as e:
        raise BadInput(f"{what}: cannot create files there ({e.strerror}); choose a writable folder") from None
    return out, what, home, lock


def prepare_output(out: str | os.PathLike, *, overwrite: bool = False, option: str = "--out") -> Staging:
    """Lock ``out`` and make a fresh staging folder for it; refuses bad targets before any work.

    Refused (:class:`BadInput`, the message naming ``option``): a path that is
    a file, an unwritable place, a folder that holds files unless
    ``overwrite``; :class:`BusyOutput` when another command holds the lock.
    With ``overwrite``, stale staging folders are removed.
    """
    out, what, home, lock = _locked_folder(out, option)
    try:
        if out.is_dir() and not overwrite:
            content = sorted(
                (p.name for p in out.iterdir() if not _own_entry(out.name, p.name)), key=lambda n: (n[0] == ".", n)
            )
            if content:
                listed = ", ".join(content[:3]) + (", ..." if len(content) > 3 else "")
                raise BadInput(
                    f"{what}: the folder already holds files ({listed}); give --overwrite to replace what "
                    "coopmanip wrote there (your own files are kept), or choose another folder"
                )
        stale = stale_partials(out)
        if overwrite:
            for p in stale:
                log.info("removing the stale staging folder %s", p)
                shutil.rmtree(p, ignore_errors=True)
        path = home / f".{out.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            path.mkdir()  # (not mkdtemp: the folder moved in gets the umask's mode, not 0700)
        except OSError as e:
            raise BadInput(f"{what}: cannot create files there ({e.strerror}); choose a writable folder") from None
    except BaseException:
        lock.release()
        raise
    return Staging(out, path, overwrite, lock, stale)


@contextmanager
def claim_file(
    out: str | os.PathLike, *, overwrite: bool = False, option: str = "-o", suffixes: tuple[str, ...] = ()
) -> Iterator[Path]:
    """Hold the single output file ``out`` (its absolute path is yielded) for a command that writes
    it with :func:`atomic_write` inside the block; everything is checked before the work starts.

    Refused (:class:`BadInput`, naming ``option``): a name not ending in one of ``suffixes`` (when
    given), a folder at ``out``, a missing folder to put it in, a folder where no file can be
    created (the lock file is created there first: ``/proc/x.gif`` fails here, not after
    rendering), an existing file unless ``overwrite``; :class:`BusyOutput` while another command
    holds it (``.NAME.lock`` beside it).
    """
    shown = Path(out)
    out = _abs(out)
    what = f"{option} {shown}"
    if out.is_dir():
        raise BadInput(f"{what}: is a folder; give a file name, e.g. {shown / ('out' + (suffixes or ('',))[0])}")
    if suffixes and out.suffix.lower() not in suffixes:
        raise BadInput(f"{what}: give a file name ending in {' or '.join(suffixes)}")
    if not out.parent.is_dir():
        raise BadInput(f"{what}: folder {out.parent} does not exist; create it first")
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise BadInput(f"{what}: the file already exists; choose another name or pass --overwrite")
    lock = _Lock(out.parent / f".{out.name}.lock")
    try:
        lock.acquire(what)
    except OSError as e:
        why = f"cannot create files in {out.parent} ({e.strerror})"
        raise BadInput(f"{what}: {why}; choose a writable folder") from None
    try:
        yield out
    finally:
        lock.release()


@dataclass
class FolderClaim:
    """A folder a resumable command (``sweep``, ``tune``'s evidence) writes into directly, file by
    file, under its locks: :meth:`record` writes the manifest (every file of the command's own
    kind there), :meth:`release` ends the claim (and removes the folders it created, if nothing
    was written into them)."""

    out: Path
    locks: list[_Lock]
    ours: Callable[[str], bool]
    created: list[Path] = field(default_factory=list)

    @property
    def lock(self) -> _Lock:
        return self.locks[-1]

    def record(self) -> None:
        """The manifest: the files under ``out`` that are the command's (its ``ours`` rule)."""
        if self.out.is_dir() and any(self.ours(f) for f in _files(self.out)):
            _write_manifest(self.out, [f for f in _files(self.out) if self.ours(f)])

    def close(self) -> None:
        """:meth:`record` (when it can: a full disk must not keep the folder locked), then
        :meth:`release`."""
        try:
            self.record()
        except OSError as e:
            log.warning("%s: the manifest could not be written (%s)", self.out, e.strerror or e)
        finally:
            self.release()

    def release(self) -> None:
        for lock in reversed(self.locks):
            lock.release()
        for d in reversed(self.created):  # innermost last created: out itself first
            try:
                d.rmdir()  # only if empty
            except OSError:
                break


def claim_folder(
    out: str | os.PathLike, *, overwrite: bool, ours: Callable[[str], bool], kind: str, option: str = "--out"
) -> FolderClaim:
    """Lock the folder ``out`` of a resumable command whose files are those ``ours(relative path)``
    accepts (``kind`` names them in messages), with ``run``'s rules for everything else.

    Without ``overwrite``, a folder holding only such files is resumed; one holding anything
    else (your files, or another command's outputs) is refused (:class:`BadInput`). With
    ``overwrite``, the command's files and every file the manifest lists (coopmanip wrote them)
    are removed, and your own files are kept. :class:`BusyOutput` while another command holds it.

    The folder is created at once (the command writes into it directly), and locked where
    :func:`prepare_output` looks for a lock both before and after it exists: beside it (in its
    nearest existing ancestor) when it is new, and inside it; so two commands never both hold it.
    """
    out, what, home, lock = _locked_folder(out, option)
    claim = FolderClaim(out, [lock], ours)
    try:
        if home != out:  # new: create it (and the missing folders above it) and lock it inside too
            missing = [p for p in (out, *out.parents) if not p.exists()]
            out.mkdir(parents=True)
            claim.created = list(reversed(missing))
            inner = _Lock(out / f".{out.name}.lock")
            inner.acquire(what)
            claim.locks.append(inner)
        content = [f for f in _files(out) if not _own_entry(out.name, f.split("/")[0])]
        listed = _read_manifest(out)
        mine = [f for f in content if ours(f)]
        coopmanip = [f for f in content if f in listed and f not in mine]
        others = [f for f in content if f not in mine and f not in coopmanip]
        if overwrite:
            for rel in mine + coopmanip:
                _remove_file(out, rel)
        elif coopmanip or others:
            shown_files = ", ".join((coopmanip + others)[:3]) + (", ..." if len(coopmanip + others) > 3 else "")
            raise BadInput(
                f"{what}: the folder holds files that are not {kind} ({shown_files}); choose another folder, or "
                "give --overwrite to start over (only what coopmanip wrote there is removed; your files are kept)"
            )
    except BaseException:
        claim.release()
        raise
    return claim


def _remove_file(out: Path, rel: str) -> None:
    """Remove ``out/rel`` and the folders it leaves empty (up to ``out``)."""
    target = out / rel
    if target.is_file() or target.is_symlink():
        target.unlink()
    parent = target.parent
    while parent != out and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def _files(root: Path) -> list[str]:
    """Relative POSIX paths of every file (and symlink) under ``root``, the manifest at its top excepted."""
    out = []
    for dirpath, _dirs, files in os.walk(root):
        for f in files:
            rel = (Path(dirpath) / f).relative_to(root).as_posix()
            if rel != MANIFEST:
                out.append(rel)
    return sorted(out)


def _read_manifest(folder: Path) -> set[str]:
    """The files coopmanip wrote into ``folder`` last time (empty without a valid manifest)."""
    try:
        files = json.loads((folder / MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return set()
    ok = set()
    for f in files if isinstance(files, list) else []:
        p = Path(str(f))
        if not p.is_absolute() and ".." not in p.parts and p.parts:
            ok.add(p.as_posix())
    return ok


def _write_manifest(folder: Path, files: list[str]) -> None:
    from .. import __version__

    with atomic_write(folder / MANIFEST) as tmp:
        tmp.write_text(json.dumps({"written_by": f"coopmanip {__version__}", "files": sorted(files)}, indent=1) + "\n")


def commit_output(staging: Staging) -> None:
    """Move the staged files to ``staging.out`` and release the lock.

    A new folder is renamed into place whole. Into an existing folder, each
    staged file replaces the file of that name; files the previous manifest
    listed that this command did not write are removed; every other file is
    kept. The new manifest lists exactly the files this command wrote.
    """
    out, src = staging.out, staging.path
    try:
        new = _files(src)
        if not out.is_dir():
            _write_manifest(src, new)
            out.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, out)
            return
        old = _read_manifest(out)
        _write_manifest(out, sorted(old | set(new)))  # an interrupted commit leaves every file ours
        for rel in new:
            target = out / rel
            if rel not in old and (target.exists() or target.is_symlink()):
                staging.replaced_foreign.append(target)
                log.warning("replaced %s (not listed in %s as written by coopmanip)", target, MANIFEST)
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.is_dir() and not target.is_symlink():
                raise BadInput(f"--out {out}: {rel} is a folder where coopmanip writes a file; move it away")
            os.replace(src / rel, target)
        for rel in sorted(old - set(new)):
            _remove_file(out, rel)
        _write_manifest(out, new)
        shutil.rmtree(src, ignore_errors=True)
    finally:
        staging.lock.release()


def discard_output(staging: Staging | None) -> None:
    """Remove the staging folder and release the lock (nothing is written to ``out``)."""
    if staging is None:
        return
    if staging.path.exists():
        shutil.rmtree(staging.path, ignore_errors=True)
    staging.lock.release()


def clean_output(out: str | os.PathLike) -> list[Path]:
    """Remove ``out``'s stale staging folders (left by killed commands); returns what was removed.

    Takes ``out``'s lock first (:class:`BusyOutput` while a command writes
    there); the folder's own files are not touched.
    """
    shown = Path(out)
    out = _abs(out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"clean {shown}: not a folder; give an output folder")
    home = _home(out)
    lock = _Lock(home / f".{out.name}.lock")
    if not _writable(home):
        raise BadInput(f"clean {shown}: {home} is not a writable folder")
    lock.acquire(f"clean {shown}")
    try:
        stale = stale_partials(out)
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)
        return stale
    finally:
        lock.release()
