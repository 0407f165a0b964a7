"""Writing result folders atomically, without ever losing a file the user had.

Files are written into a temporary sibling folder ``.NAME.fishocp-tmp-PID-XXXX`` (holding the
marker :data:`STAGING_MARKER`, which names its process), which replaces the
target only when every file is complete: an interrupted or failed run leaves the previous
results intact and no half-written folder.  The target may only be

* a path that does not exist yet (its parent is created, and must be writable),
* an empty folder, or
* an earlier fishocp result folder, recognised by its marker file :data:`MARKER` (or, for a
  folder written before the marker existed, a summary.json that names a ``fishocp_version``).

Anything else — a regular file, a folder holding other files — is refused before any work
(:func:`check_target`, a :class:`~fishocp.errors.ProblemError`).  When an earlier result is
replaced, every entry in it that fishocp did not write (not in its marker's list) is carried
over into the new folder, so a note a user left in a result folder survives a re-run.
Staging folders of runs that were killed (their process is gone) are removed by the next run
into the same parent folder; a swap cut short between its two renames is completed.
"""
from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from fishocp.runtime import interrupt
from fishocp.errors import ProblemError
from fishocp.io.formats import export_files
from fishocp.io.jsonio import to_jsonable, write_json

#: the marker file of a result folder: what wrote it and which files are its own
MARKER = ".fishocp-result.json"
#: files fishocp writes (for result folders older than the marker)
#: the servo files of an export (``fishocp export RESULT --out DIR``): every registered
#: format's (fishocp.io.formats) and servo_meta.json
EXPORT_OUTPUTS = export_files()
KNOWN_OUTPUTS = {"summary.json", "run.json", "report.md", "solution.csv", "trajectory.csv",
                 "path.csv", "inverse.csv", "path.png", "tail.png", "states.png",
                 "inverse.png"} | EXPORT_OUTPUTS
_FIGURES = ("path", "tail", "states", "inverse", "closed_loop", "live", "identify")
#: every name a fishocp command writes into a result folder: a file of one of these names
#: that the folder's marker does not list is the user's, and the folder is refused
OUTPUT_NAMES = (KNOWN_OUTPUTS | EXPORT_OUTPUTS |
                {f"{n}.{x}" for n in _FIGURES for x in ("png", "pdf", "svg")} |
                {"camera.csv", "closed_loop.csv", "closed_loop.json", "closed_loop_study.json",
                 "commands.csv", "events.txt", "identified.yaml", "identify.json", "live.json",
                 "replans.csv", "servo_executed.csv", "truth.csv", "problem.yaml"})


class WriteError(Exception):
    """Writing a result failed after the work was done (disk full, file size limit, ...):
    ``partial`` is where what was written was kept."""

    def __init__(self, target: Path, exc: OSError, partial: Path | None):
        self.target, self.partial = target, partial
        where = f"; what was written is kept in {partial}" if partial else ""
        super().__init__(f"writing {target} failed: {exc.strerror or exc}{where}")


#: the file beside summary.json that holds how long the run took and where: the timings vary
#: from run to run and machine to machine, so they are kept out of the result itself (a
#: re-run of the same problem writes the same summary.json; git ignores run.json)
RUN_FILE = "run.json"
#: summary keys that are timings (seconds of the run, not of the fish) or other facts of the
#: run (its workers, whether it continued from a search kept, fishocp.runtime.cache) and go to run.json;
#: RUN_GROUPS: keys whose whole value does (the closed loop's re-plan times)
RUN_KEYS = frozenset({"time_s", "elapsed_s", "cpu_s", "ipopt_time_s", "workers",
                      "continued_from_kept_search"})
RUN_GROUPS = frozenset({"replan_time_s"})


def _split_run(obj, prefix: str, run: dict):
    if isinstance(obj, dict):
        kept = {}
        for k, v in obj.items():
            if (k in RUN_KEYS and not isinstance(v, (dict, list))) or k in RUN_GROUPS:
                run[f"{prefix}{k}"] = v
            else:
                kept[k] = _split_run(v, f"{prefix}{k}.", run)
        return kept
    if isinstance(obj, list):
        return [_split_run(v, f"{prefix[:-1]}[{i}].", run) for i, v in enumerate(obj)]
    return obj


def split_run(summary: dict) -> tuple[dict, dict]:
    """``summary`` without its timings (:data:`RUN_KEYS`), and the timings by their dotted
    path (``"search.candidates[0].time_s"``), as :data:`RUN_FILE` holds them."""
    run: dict = {}
    return _split_run(summary, "", run), run


def merge_run(summary: dict, run: dict) -> dict:
    """``summary`` with the timings of :func:`split_run` put back where they were (a path
    that no longer leads anywhere is skipped)."""
    for path, value in run.items():
        node, parts = summary, path.replace("]", "").replace("[", ".").split(".")
        try:
            for part in parts[:-1]:
                node = node[int(part)] if isinstance(node, list) else node[part]
            if isinstance(node, dict):
                node[parts[-1]] = value
        except (KeyError, IndexError, ValueError, TypeError):
            continue
    return summary


def write_summary(folder: Path, summary: dict, name: str = "summary.json",
                  extra_run: dict | None = None) -> None:
    """``folder``/``name`` (summary.json) without the timings, and the timings (and
    ``extra_run``) in ``folder``/run.json."""
    kept, run = split_run(to_jsonable(summary))
    write_json(Path(folder) / name, kept)
    write_json(Path(folder) / RUN_FILE, {"note": f"timings of the run that wrote {name} [s]; "
                                         "they vary from run to run", "timings": run,
                                         **to_jsonable(extra_run or {})})


def read_summary(result_dir: Path, *, need: tuple = ()) -> dict:
    """summary.json of a result folder as a dict holding the keys ``need``; anything else
    (missing, not JSON, not a mapping, keys missing) is a ProblemError naming the file."""
    f = Path(result_dir) / "summary.json"
    if not f.is_file():
        raise ProblemError(result_dir, "", "no summary.json: not a fishocp result folder")
    try:
        s = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ProblemError(f, "", f"not a readable JSON file ({exc})") from None
    if not isinstance(s, dict):
        raise ProblemError(f, "", f"must hold a JSON object, got a {type(s).__name__}")
    missing = [k for k in need if k not in s]
    if missing:
        raise ProblemError(f, missing[0], "missing: this summary.json was not written by "
                           "`fishocp solve` (or was edited)")
    try:                                     # the timings, where the run left them
        run = json.loads((Path(result_dir) / RUN_FILE).read_text(encoding="utf-8"))
        if isinstance(run, dict) and isinstance(run.get("timings"), dict):
            merge_run(s, run["timings"])
    except (OSError, UnicodeDecodeError, ValueError):
        pass
    return s


def is_result_dir(path: Path) -> bool:
    """A folder written by fishocp: its marker, or — a folder older than the marker — a
    summary.json naming a ``fishocp_version`` beside nothing but files fishocp writes (a copied
    summary.json among a user's files does not make their folder a result)."""
    path = Path(path)
    if (path / MARKER).is_file():
        return True
    try:
        s = json.loads((path / "summary.json").read_text(encoding="utf-8"))
        names = {p.name for p in path.iterdir()}
    except (OSError, ValueError):
        return False
    return isinstance(s, dict) and "fishocp_version" in s and names <= KNOWN_OUTPUTS


def users_outputs(path: Path) -> list[str]:
    """Entries of result folder ``path`` that bear an output's name (:data:`OUTPUT_NAMES`) but
    that its marker does not list: the user's files, which a new result would replace."""
    path = Path(path)
    if not (path / MARKER).is_file():
        return []
    mine = own_files(path)
    try:
        return sorted(p.name for p in path.iterdir()
                      if p.name in OUTPUT_NAMES and p.name not in mine)
    except OSError:
        return []


def own_files(path: Path) -> set[str]:
    """The entries of result folder ``path`` that fishocp wrote."""
    try:
        m = json.loads((Path(path) / MARKER).read_text(encoding="utf-8"))
        return set(m["files"]) | {MARKER}
    except (OSError, ValueError, KeyError, TypeError):
        return KNOWN_OUTPUTS | {MARKER}


def claim(folder: Path, name: str) -> None:
    """Add ``name``, just written into result folder ``folder`` in place (report.md), to its
    marker's list of fishocp's files."""
    m = Path(folder) / MARKER
    try:
        d = json.loads(m.read_text(encoding="utf-8"))
        files = set(d["files"])
    except (OSError, ValueError, KeyError, TypeError):
        return                                    # an older result: KNOWN_OUTPUTS apply
    if name in files:
        return
    d["files"] = sorted(files | {name})
    tmp = m.with_name(f"{MARKER}.fishocp-tmp-{os.getpid()}")
    tmp.write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, m)


class FolderLock:
    """An exclusive lock on the result folder ``target`` while a study writes into it: an
    flock on ``.NAME.fishocp-lock`` beside it, taken without waiting (a second study into the
    same folder is refused, :class:`~fishocp.errors.ProblemError`), released — and the lock
    file removed — by :meth:`release` or when the process ends."""

    def __init__(self, target: Path, key: str = "--out"):
        import fcntl

        target = Path(target)
        self.path = target.parent / f".{target.name}.fishocp-lock"
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise ProblemError(target, key, f"another fishocp study is writing into it "
                                   f"now (process {holder}, lock {self.path.name}); wait for it "
                                   "or give another folder") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:                         # not a lock file its last holder just removed
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None


#: the JSON file that names the command of each kind of result folder
COMMAND_FILES = ("summary.json", "identify.json", "sweep.json", "robust.json",
                 "closed_loop.json", "closed_loop_study.json")


def result_command(path: Path) -> str | None:
    """The command that wrote result folder ``path`` (solve, simulate, inverse, identify,
    sweep, robust, closed-loop), or None when it cannot be told."""
    for name in COMMAND_FILES:
        try:
            s = json.loads((Path(path) / name).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(s, dict) and isinstance(s.get("command"), str):
            return s["command"]
    return None


def check_target(target: Path, key: str = "--out", command: str | None = None) -> None:
    """Refuse, before any work, a target that may not receive a result (module docstring),
    one whose parent cannot be written, and — given the ``command`` about to write — an
    earlier result of another command (its files, perhaps this command's inputs, would be
    replaced by files of another kind).  The current folder and its parents are refused (a
    result replaces its folder; the shell would be left in a deleted one), and so is a path
    the file system cannot hold (a name over 255 bytes)."""
    target = Path(target)
    try:
        _check_target(target, key, command)
    except OSError as exc:
        raise ProblemError(target if len(str(target)) < 120 else Path(str(target)[:60] + "..."),
                           key, f"cannot be used: {exc.strerror or exc}") from None


def _check_target(target: Path, key: str, command: str | None) -> None:
    here = Path.cwd().resolve()
    whole = target.resolve()
    if whole == here or whole in here.parents:
        raise ProblemError(target, key, "is the current folder (or holds it); a result "
                           "replaces its whole folder: give a folder name, such as results/run1")
    if target.is_symlink() or (target.exists() and not target.is_dir()):
        raise ProblemError(target, key, "is not a folder (an existing file is never "
                           "replaced); give a new folder, an empty one or an earlier result")
    if target.is_dir():
        entries = sorted(p.name + ("/" if p.is_dir() else "") for p in target.iterdir())
        if entries and not is_result_dir(target):
            shown = ", ".join(entries[:4]) + (f" and {len(entries) - 4} more"
                                              if len(entries) > 4 else "")
            raise ProblemError(target, key, f"holds files that are not a fishocp result "
                               f"({shown}); give a new folder, an empty one or an earlier result")
        theirs = users_outputs(target) if entries else []
        if theirs:
            raise ProblemError(target, key, f"holds {', '.join(theirs)}, which fishocp did not "
                               f"write (its marker {MARKER} does not list "
                               f"{'it' if len(theirs) == 1 else 'them'}); a new result would "
                               "replace it: move it or give another folder")
        earlier = result_command(target) if entries and command is not None else None
        if earlier is not None and earlier != command:
            raise ProblemError(target, key, f"holds a `fishocp {earlier}` result; `fishocp "
                               f"{command}` does not replace it: give another folder")
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f".{target.name}.probe-", dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise ProblemError(target, key, f"cannot write into {parent}: "
                           f"{exc.strerror or exc}") from None


#: the staging folders' names (a fishocp-specific word, the process and a random token) and
#: the marker inside a temporary one naming its process: cleanup touches only folders that
#: match, carry fishocp's marker (the staging marker, or an earlier result's) and whose
#: process is gone — never a user's ``.cache.old-3999999``
_STAGING = re.compile(r"^\.(?P<name>.+)\.fishocp-(?P<kind>tmp|old)-(?P<pid>\d+)-"
                      r"(?P<token>[A-Za-z0-9_]+)$")
STAGING_MARKER = ".fishocp-staging"
#: the process that supervises this one (:mod:`fishocp.cli.supervise`), or None: a result is moved
#: into place only while it lives
PARENT: int | None = None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(parent: Path) -> None:
    """Remove the staging folders of killed runs in ``parent``; complete a cut swap (the old
    result moved aside, the new one not yet in place: the old one goes back).  Only folders
    named as fishocp names them *and* carrying its marker are touched (:data:`_STAGING`)."""
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return
    for p in entries:
        m = _STAGING.match(p.name)
        if not m or not p.is_dir() or p.is_symlink() or _alive(int(m["pid"])):
            continue
        if m["kind"] == "tmp":
            try:
                owner = json.loads((p / STAGING_MARKER).read_text(encoding="utf-8"))["pid"]
            except (OSError, ValueError, KeyError, TypeError):
                continue                      # not fishocp's staging folder
            if owner != int(m["pid"]):
                continue
            shutil.rmtree(p, ignore_errors=True)
            continue
        if not is_result_dir(p):              # "old": an earlier result moved aside
            continue
        target = p.parent / m["name"]
        if not target.exists():
            os.replace(p, target)
        else:
            shutil.rmtree(p, ignore_errors=True)


def mark_folder(folder: Path) -> None:
    """Mark ``folder`` (inside a staged result folder) as fishocp's own result folder,
    listing the files in it, as :func:`staged_dir` marks the folder it moves into place."""
    from fishocp._version import __version__

    written = sorted(p.name for p in Path(folder).iterdir() if p.name != MARKER)
    (Path(folder) / MARKER).write_text(json.dumps({"fishocp_version": __version__,
                                                   "files": written}, indent=1) + "\n",
                                       encoding="utf-8")


@contextlib.contextmanager
def staged_dir(target: Path, *, update: bool = False, command: str | None = None):
    """Yield a temporary folder; on success it replaces ``target`` (module docstring).

    With ``update=True`` the temporary folder starts as a copy of the existing ``target``, so a
    command can add or replace some files of a result folder (``fishocp export``) atomically.
    An OSError while writing (disk full, file size limit) keeps what was written in a
    ``.NAME.fishocp-partial-PID`` folder and raises :class:`WriteError`.
    """
    target = Path(target)
    check_target(target, command=command)
    clean_stale(target.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.fishocp-tmp-{os.getpid()}-",
                                dir=target.parent))
    (tmp / STAGING_MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n", encoding="utf-8")
    mask = os.umask(0)                   # mkdtemp makes it private; a result folder is not
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)
    try:
        if update and target.is_dir():
            shutil.copytree(target, tmp, dirs_exist_ok=True)
        yield tmp
        (tmp / STAGING_MARKER).unlink(missing_ok=True)    # the result is complete
        mine = own_files(target) if target.exists() else set()
        theirs = ({p.name for p in target.iterdir()} - mine) if update and target.exists() \
            else set()                            # copied in with the update: still the user's
        written = sorted(p.name for p in tmp.iterdir() if p.name not in theirs | {MARKER})
        old = None
        if target.exists():
            for p in target.iterdir():           # the user's entries travel with the result
                if p.name not in mine and not (tmp / p.name).exists():
                    if p.is_dir():
                        shutil.copytree(p, tmp / p.name, symlinks=True)
                    else:
                        shutil.copy2(p, tmp / p.name, follow_symlinks=False)
        from fishocp._version import __version__
        (tmp / MARKER).write_text(json.dumps({"fishocp_version": __version__,
                                              "files": written}, indent=1) + "\n",
                                  encoding="utf-8")
        with interrupt.deferred():           # the two renames are never cut apart
            if PARENT is not None and os.getppid() != PARENT:
                raise interrupt.Interrupted(9)   # the supervisor is gone: nothing replaced
            if target.exists():
                old = target.parent / (f".{target.name}.fishocp-old-{os.getpid()}-"
                                       f"{os.urandom(4).hex()}")
                os.replace(target, old)
            os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        partial = target.parent / f".{target.name}.fishocp-partial-{os.getpid()}"
        try:
            os.replace(tmp, partial)
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
            partial = None
        raise WriteError(target, exc, partial) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
