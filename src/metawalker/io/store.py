"""The results folder: one sub-folder per finished run, written atomically, checked on reading.

Layout::

    OUT/
      .metawalker       marker: this folder was made by metawalker (JSON)
      .lock             held (``flock``) by the one sweep working here; says who
      runs/<run_id>/    task.json, config.json, curve.csv, policy.npz, summary.json
                        [, evaluation.json], and files.json last: the size and
                        SHA-256 of every other file; the folder appears in one
                        rename, so a folder that exists is a finished run
      failed/<run_id>.json   the error of a run that failed (removed when it succeeds)
      quarantine/<run_id>-<time>/   finished runs whose files did not match files.json,
                        with ``problems.json`` saying which file and how
      manifest.json     which experiments use which runs
      report/ best/     written by the report

A run is built in ``runs/.tmp-<run_id>-<pid>/`` and renamed into place when
complete; leftovers of a process that no longer lives are removed at the next
start, those of a live process never.

A results folder belongs to one sweep at a time: :meth:`ResultsStore.owned`
takes an exclusive ``flock`` on ``OUT/.lock`` (the operating system releases
it when the process dies, however it dies) and refuses a second sweep with a
:class:`FolderBusyError` naming the holder. It also refuses a non-empty folder
that metawalker did not make (no ``.metawalker`` marker) unless asked to adopt it.

The SHA-256 sums in ``files.json`` detect corruption and hand edits; they are
not a signature (anyone who can edit a file can rewrite ``files.json`` too).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import shutil
import socket
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from metawalker import __version__
from metawalker.io.files import read_json, write_json_atomic

MARKER = ".metawalker"
"""The file that says a folder was made by metawalker (JSON: kind, created, version)."""
LOCK = ".lock"
"""The lock file of a results folder (its content names the holder)."""
FILES = "files.json"
"""The integrity record of a finished run: ``{name: {"size": bytes, "sha256": hex}}``."""
REQUIRED = {
    "learn": ("task.json", "config.json", "curve.csv", "policy.npz", "summary.json"),
    "learn_eval": ("task.json", "config.json", "curve.csv", "policy.npz", "summary.json", "evaluation.json"),
    "pd_eval": ("task.json", "evaluation.json"),
    "deeprl": ("task.json", "curve.csv", "summary.json"),
}
"""The files every finished run of a task kind must have."""

_TEMP = re.compile(r"^\.tmp-(?P<run_id>.+)-(?P<pid>\d+)$")
_HELD: dict[str, list[Any]] = {}  # lock path -> [open file, depth], for re-entry in one process


class FolderBusyError(RuntimeError):
    """Another live process holds the results folder; the message names it (pid, host, start)."""


class NotOurFolderError(RuntimeError):
    """A non-empty folder that metawalker did not make; the message says how to adopt it."""


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's content (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # a sweep starting now has no run of its own under way
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A killed worker whose parent died too may linger as a zombie until someone reaps it.
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def check_writable(folder: Path) -> None:
    """Raise ``PermissionError`` naming ``folder`` unless a file can be created in it."""
    try:
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise PermissionError(f"cannot write in {folder}: {exc.strerror or exc}") from None


def _is_manifest(text: str) -> bool:
    data = json.loads(text)
    return isinstance(data, dict) and isinstance(data.get("experiments"), list)


def _is_results(text: str) -> bool:
    return isinstance(json.loads(text), dict)


REPORT_TITLE = "# metawalker "
"""How every report.md metawalker writes begins."""
WRITTEN_BY_SWEEPS = {
    "manifest.json": _is_manifest,
    "report/report.md": lambda text: text.startswith(REPORT_TITLE),
    "report/results.json": _is_results,
}
"""The files of fixed name a sweep and its report write, each with a test that an existing one is
metawalker's (else adopting the folder would replace a file of the user's)."""


def check_ours(path: Path, name: str) -> None:
    """Raise :class:`NotOurFolderError` if ``path`` exists and is not the metawalker file ``name``
    (a key of :data:`WRITTEN_BY_SWEEPS`)."""
    if not path.is_file():
        return
    try:
        ours = WRITTEN_BY_SWEEPS[name](path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        ours = False
    if not ours:
        raise NotOurFolderError(
            f"{path} is not a file metawalker wrote, and a sweep or report would write its own {name} "
            "there: it is never replaced; move it away or choose another folder"
        )


class OtherPhysicsError(NotOurFolderError):
    """A results folder holds finished runs made with another physics-engine version."""


def check_physics(root: Path, allow: bool = False) -> None:
    """Refuse (:class:`OtherPhysicsError`) a results folder whose finished runs were made with
    another MuJoCo than this one (their ``task.json`` ``platform.mujoco``), unless ``allow``:
    their figures and this one's would mix two physics engines. Runs written before the
    version was recorded say nothing and are accepted."""
    import mujoco

    if allow or not (root / "runs").is_dir():
        return
    other: dict[str, int] = {}
    for task in (root / "runs").glob("*/task.json"):
        try:
            version = read_json(task).get("platform", {}).get("mujoco")
        except (ValueError, AttributeError):
            continue  # the integrity check names it
        if isinstance(version, str) and version != mujoco.__version__:
            other[version] = other.get(version, 0) + 1
    if other:
        made = ", ".join(f"{n} with MuJoCo {v}" for v, n in sorted(other.items()))
        raise OtherPhysicsError(
            f"{root} holds finished runs made {made}, and this is MuJoCo {mujoco.__version__}: adopting "
            "them would mix two physics engines in one report; use another folder, install the "
            "locked versions (./run), or --allow-other-physics to adopt them anyway"
        )


def claim_folder(root: str | Path, kind: str, force: bool = False, other_physics: bool = False) -> Path:
    """Make ``root`` metawalker's, or check that it is.

    A missing or empty folder is created and marked; a folder with the marker
    of the same ``kind`` is accepted; any other non-empty folder raises
    :class:`NotOurFolderError` unless ``force`` (then it is adopted: marked,
    and nothing in it deleted or replaced: a folder holding a file of the
    user's where a sweep writes its own, :data:`WRITTEN_BY_SWEEPS`, is refused).
    Finished runs of another MuJoCo are refused unless ``other_physics`` (:func:`check_physics`).
    """
    root = Path(root)
    check_physics(root, other_physics)
    marker = root / MARKER
    if marker.is_file():
        try:
            data = read_json(marker)
        except ValueError:
            data = None
        if not isinstance(data, dict) or data.get("kind") != kind:
            if not force:
                raise NotOurFolderError(
                    f"{root} was made by metawalker for something else "
                    f"({data.get('kind') if isinstance(data, dict) else 'unreadable marker'!s}, "
                    f"not {kind}); choose another folder, or --force to adopt it"
                )
        else:
            check_writable(root)
            return root
    elif root.exists():
        if not root.is_dir():
            raise NotOurFolderError(f"{root} is a file, not a folder")
        if any(root.iterdir()) and not force:
            raise NotOurFolderError(
                f"{root} is not empty and was not made by metawalker (no {MARKER} file); "
                "choose a new or empty folder, or --force to adopt it (nothing in it is deleted)"
            )
        for name in WRITTEN_BY_SWEEPS:
            check_ours(root / name, name)
    root.mkdir(parents=True, exist_ok=True)
    check_writable(root)
    write_json_atomic(
        marker, {"kind": kind, "created": time.strftime("%Y-%m-%d %H:%M:%S"), "metawalker": __version__}
    )
    return root


@contextlib.contextmanager
def folder_lock(root: str | Path, wait: bool = False) -> Iterator[None]:
    """Hold the exclusive lock of ``root`` (re-entrant within one process).

    :param wait: block until the lock is free (default: refuse at once with a
        :class:`FolderBusyError` naming the holder).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = (root / LOCK).resolve()
    key = str(path)
    if key in _HELD and _HELD[key][2] == os.getpid():
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    fh = open(path, "a+")  # noqa: SIM115 - held for the duration of the context
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise FolderBusyError(
                f"{root} is in use by {holder}; wait for it to finish (or stop it) and run again"
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(
            f"pid {os.getpid()} on {socket.gethostname()}, started {time.strftime('%Y-%m-%d %H:%M:%S')}\n"
        )
        fh.flush()
        _HELD[key] = [fh, 1, os.getpid()]
        try:
            yield
        finally:
            del _HELD[key]
    finally:
        fh.close()  # releases the lock


AT_FDCWD = -100
RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux ``renameat2``); ``False`` if not available."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE)
    return rc == 0


LEARN_FILES = ("config.json", "curve.csv", "policy.npz", "summary.json")
"""The files ``metawalker learn`` writes into its folder (besides the marker)."""


def _made_by(folder: Path, kind: str) -> bool:
    """Whether ``folder`` carries the marker of ``kind``, or is a ``learn`` folder written before
    learn folders were marked (a ``summary.json`` and nothing but :data:`LEARN_FILES`)."""
    marker = folder / MARKER
    if marker.is_file():
        try:
            data = read_json(marker)
        except ValueError:
            return False
        return isinstance(data, dict) and data.get("kind") == kind
    names = {p.name for p in folder.iterdir()}
    return kind == "learn" and "summary.json" in names and names <= set(LEARN_FILES)


def _is_empty(folder: Path, kind: str) -> bool:
    """Nothing in ``folder``, or nothing but the marker of ``kind``."""
    names = {p.name for p in folder.iterdir()}
    return names <= {MARKER} and (not names or _made_by(folder, kind))


def check_replaceable(final: str | Path, replace: bool = False, kind: str = "learn") -> None:
    """Raise unless a folder may be (re)built at ``final``: new, empty, or ``replace`` asked for
    and ``final`` made by metawalker ``kind``.

    :class:`NotOurFolderError` for a file, a non-empty folder (without ``replace``)
    or a folder that metawalker ``kind`` did not make (even with ``replace``: it
    is never deleted), ``PermissionError`` if its parent cannot be written.
    """
    final = Path(final).resolve()
    if final.exists() and not final.is_dir():
        raise NotOurFolderError(f"{final} is a file, not a folder")
    if final.is_dir() and not _is_empty(final, kind):
        if not _made_by(final, kind):
            raise NotOurFolderError(
                f"{final} is not empty and was not made by metawalker {kind} (no {MARKER} file of a "
                f"{kind} folder), so it is never replaced; choose a new or empty folder"
            )
        if not replace:
            raise NotOurFolderError(
                f"{final} exists and is not empty; choose another folder, or --force to replace it "
                "(the old one is kept until the new one is complete)"
            )
    final.parent.mkdir(parents=True, exist_ok=True)
    check_writable(final.parent)


def _mark(folder: Path, kind: str) -> None:
    write_json_atomic(
        folder / MARKER,
        {"kind": kind, "created": time.strftime("%Y-%m-%d %H:%M:%S"), "metawalker": __version__},
    )


@contextlib.contextmanager
def _dir_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the folder itself (no lock file in it); refuse at once
    with a :class:`FolderBusyError` naming the live process that builds it beside it."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            pids = sorted(
                int(m.group(1))
                for p in folder.parent.glob(f".{glob_escape(folder.name)}.tmp-*")
                if (m := re.fullmatch(r".*\.tmp-(\d+)", p.name)) and _pid_alive(int(m.group(1)))
            )
            holder = f"pid {pids[0]}" if pids else "another process"
            raise FolderBusyError(
                f"{folder} is in use by {holder} (building it); wait for it to finish (or stop it) "
                "and run again, or choose another folder"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters quoted."""
    return re.sub(r"([*?\[])", r"[\1]", name)


@contextlib.contextmanager
def staged_folder(final: str | Path, replace: bool = False, kind: str = "learn") -> Iterator[Path]:
    """A temporary folder beside ``final`` to build it in; put in place whole when the block ends.

    ``final`` is held for the whole block: a new one is created (empty) at
    once and locked (``flock`` on the folder), so a second process building the
    same folder is refused with a :class:`FolderBusyError` naming the first.
    An existing non-empty ``final`` raises :class:`NotOurFolderError` unless
    ``replace`` and it is ``kind``'s (:func:`check_replaceable`); then the old
    folder stays untouched until the new one is complete and the two are
    swapped in one step (``renameat2`` on Linux, else two renames). The new
    folder carries the marker of ``kind``. If the block raises, the temporary
    folder is removed and ``final`` is as it was (a folder created for the
    block is removed again).
    """
    final = Path(final).resolve()
    check_replaceable(final, replace, kind)
    created = not final.exists()
    final.mkdir(exist_ok=True)
    try:
        with _dir_lock(final):
            check_replaceable(final, replace, kind)  # again, now that no other build can change it
            temp = final.parent / f".{final.name}.tmp-{os.getpid()}"
            if temp.exists():
                shutil.rmtree(temp)
            temp.mkdir()
            try:
                yield temp
                _mark(temp, kind)
            except BaseException:
                shutil.rmtree(temp, ignore_errors=True)
                raise
            if not final.exists():
                os.replace(temp, final)
            elif not _exchange(temp, final):
                old = final.parent / f".{final.name}.old-{os.getpid()}"
                os.replace(final, old)
                os.replace(temp, final)
                shutil.rmtree(old, ignore_errors=True)
            else:
                shutil.rmtree(temp, ignore_errors=True)  # now the old folder
            created = False
    finally:
        if created and final.is_dir() and not any(final.iterdir()):
            final.rmdir()


class ResultsStore:
    """A results folder.

    :param root: the folder (its ``runs/`` is created if needed).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.runs = self.root / "runs"
        self.failed_dir = self.root / "failed"
        self.quarantine_dir = self.root / "quarantine"
        self.runs.mkdir(parents=True, exist_ok=True)

    def finished(self) -> set[str]:
        """Ids of the runs that are complete (committed with their ``files.json``)."""
        return {
            p.name
            for p in self.runs.iterdir()
            if p.is_dir() and not p.name.startswith(".") and (p / FILES).is_file()
        }

    def failures(self) -> dict[str, dict[str, Any]]:
        """Recorded failures, by run id."""
        if not self.failed_dir.is_dir():
            return {}
        out = {}
        for p in sorted(self.failed_dir.glob("*.json")):
            try:
                record = json.loads(p.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                record = None
            out[p.stem] = record if isinstance(record, dict) else {"error": "unreadable failure record"}
        return out

    def temp_folder(self, run_id: str) -> Path:
        """A fresh private folder to build a run in (named after this process)."""
        path = self.runs / f".tmp-{run_id}-{os.getpid()}"
        if path.exists():
            shutil.rmtree(path)
        path.mkdir(parents=True)
        return path

    def commit(self, run_id: str, temp: Path) -> Path:
        """Record a completed temp folder's files (``files.json``), move it into place, clear its failure."""
        final = self.runs / run_id
        if final.exists():  # finished meanwhile (should not happen under the folder lock)
            shutil.rmtree(temp, ignore_errors=True)
            return final
        record = {
            p.name: {"size": p.stat().st_size, "sha256": sha256_file(p)}
            for p in sorted(temp.iterdir())
            if p.is_file() and p.name != FILES
        }
        write_json_atomic(temp / FILES, record)
        os.replace(temp, final)
        (self.failed_dir / f"{run_id}.json").unlink(missing_ok=True)
        return final

    def write_files(self, run_id: str, files: dict[str, bytes]) -> Path:
        """Write a run from file contents (runs computed elsewhere, e.g. on a cluster)."""
        temp = self.temp_folder(run_id)
        for name, data in files.items():
            (temp / Path(name).name).write_bytes(data)
        return self.commit(run_id, temp)

    def record_failure(self, run_id: str, error: str, detail: str = "") -> None:
        """Record that a run failed (its error and traceback or exit status)."""
        self.failed_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(
            self.failed_dir / f"{run_id}.json", {"run_id": run_id, "error": error, "detail": detail}
        )

    def verify(self, run_id: str) -> list[str]:
        """What is wrong with a finished run's files (empty if nothing): each problem names its file."""
        folder = self.runs / run_id
        try:
            record = read_json(folder / FILES)
        except ValueError as exc:
            return [str(exc)]
        if not isinstance(record, dict) or not all(
            isinstance(v, dict) and isinstance(v.get("size"), int) and isinstance(v.get("sha256"), str)
            for v in record.values()
        ):
            return [f"{folder / FILES}: not a list of file sizes and hashes"]
        problems = []
        for name, want in sorted(record.items()):
            path = folder / Path(name).name
            if not path.is_file():
                problems.append(f"{path}: missing")
            elif path.stat().st_size != want["size"]:
                problems.append(
                    f"{path}: {path.stat().st_size} bytes, {want['size']} recorded (truncated or edited)"
                )
            elif sha256_file(path) != want["sha256"]:
                problems.append(f"{path}: content differs from its recorded SHA-256 (corrupt or edited)")
        kind = None
        if "task.json" in record and not problems:
            try:
                task = read_json(folder / "task.json")
                kind = task.get("kind") if isinstance(task, dict) else None
            except ValueError as exc:
                problems.append(str(exc))
        for name in REQUIRED.get(kind or "", ("task.json",)):
            if name not in record:
                problems.append(f"{folder / name}: missing (never recorded)")
        return problems

    def verify_all(self) -> dict[str, list[str]]:
        """The finished runs whose files are wrong, with their problems."""
        bad = {}
        for run_id in sorted(self.finished()):
            problems = self.verify(run_id)
            if problems:
                bad[run_id] = problems
        return bad

    def quarantine(self, run_id: str, problems: list[str]) -> Path:
        """Move a finished run out of ``runs/`` into ``quarantine/``, with its problems beside it."""
        self.quarantine_dir.mkdir(parents=True, exist_ok=True)
        dest = self.quarantine_dir / f"{run_id}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        os.replace(self.runs / run_id, dest)
        write_json_atomic(dest / "problems.json", {"run_id": run_id, "problems": problems})
        return dest

    def cleanup(self) -> int:
        """Remove half-built run folders of processes that no longer live; returns how many.

        Only folders named like metawalker's own (``.tmp-<run_id>-<pid>``) are
        considered, and never one whose process is alive.
        """
        n = 0
        for p in self.runs.glob(".tmp-*"):
            m = _TEMP.match(p.name)
            if m is None or not p.is_dir() or _pid_alive(int(m["pid"])):
                continue
            shutil.rmtree(p, ignore_errors=True)
            n += 1
        return n


def describe_exception(exc: BaseException) -> tuple[str, str]:
    """(one-line error, traceback) of an exception."""
    line = f"{type(exc).__name__}: {exc}".splitlines()[0]
    return line, "".join(traceback.format_exception(exc))
