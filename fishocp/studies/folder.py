"""A study's result folder: its table of cases (one row a case, written as each finishes, so
that an interrupted study keeps what it did and continues from it), its fingerprint and the
versions it ran with."""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError

# ============================================================================ the folder
#: where and how long a study ran — machine facts, not results: kept in the study's run.json
#: (its description's) and cases/NNNNN.run.json (each case's), which git ignores, so that a
#: study run again on another machine leaves its tracked files as they were; the study's
#: result (StudyResult.summary, each row) carries them all the same
STUDY_RUN_KEYS = ("scheduler", "dashboard", "workers", "resumed", "wall_time_s",
                  "wall_time_total_s", "versions", "replan_time_p95_s")
CASE_RUN_KEYS = ("time_s", "worker", "replan_time_median_s", "replan_time_p95_s")


def _split_keys(record: dict, keys) -> tuple[dict, dict]:
    """(the record less ``keys``, the record's ``keys``)."""
    return ({k: v for k, v in record.items() if k not in keys},
            {k: record[k] for k in keys if k in record})


class StudyFolder:
    """A study's result folder, written as the cases finish (module docstring).

    ``cases/NNNNN.json`` holds a case's values and row; the table (``<kind>.csv``) is
    rewritten from them in case order after each; ``<kind>.json`` describes the study and its
    fingerprint (the problem or plan, and the varied keys).  A folder holding a study with the
    same fingerprint is resumed; a new or empty folder is started; anything else is refused
    (a user's files are never replaced)."""

    def __init__(self, target, kind: str, fingerprint: str, columns: tuple, identity=None):
        from fishocp.io.folders import check_target

        self.dir, self.kind, self.fingerprint = Path(target), kind, fingerprint
        # what a study is of (a robustness study: the result folder and the variations),
        # apart from that folder's contents: a complete earlier study of the same identity
        # whose plan was solved again is replaced (None: never)
        self.identity = None if identity is None else _fingerprint(identity)
        self.columns = columns
        self.final = None           # a complete earlier study this one replaces when done
        check_target(self.dir)
        self.lock = None
        self._check_earlier(kind, fingerprint)

    def take(self) -> None:
        """Lock the folder for this study (a second one into it is refused) and check again,
        under the lock, what it holds: another study may have written it since."""
        from fishocp.io.folders import FolderLock

        self.lock = FolderLock(self.dir)
        try:
            self.final = None
            self._check_earlier(self.kind, self.fingerprint)
        except BaseException:
            self.release()
            raise

    def release(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def _check_earlier(self, kind: str, fingerprint: str) -> None:
        from fishocp.io.folders import is_result_dir

        meta = self.dir / f"{kind}.json"
        entries = list(self.dir.iterdir()) if self.dir.is_dir() else []
        if entries:
            try:
                m = json.loads(meta.read_text(encoding="utf-8"))
                old, old_status, old_id = m["fingerprint"], m.get("status"), m.get("identity")
            except (OSError, ValueError, KeyError, TypeError):
                old = old_status = old_id = None
            if old != fingerprint and old is not None and old_status == "complete" and \
                    self.identity is not None and old_id == self.identity and \
                    is_result_dir(self.dir):
                # a complete study of the same plan folder and variations, whose plan was
                # solved again: this one runs beside it and replaces it once complete
                self.final = self.dir
            elif old != fingerprint:
                what = (f"a different {kind}" if old_status == "complete" else
                        f"an unfinished, different {kind}") if old else (
                    "another fishocp result" if is_result_dir(self.dir) else "other files")
                raise ProblemError(self.dir, "--out", f"holds {what}; give a new folder (an "
                                   f"interrupted {kind} is resumed only by the same command)")

    def stage(self) -> None:
        """Write into a staging folder beside the complete study this one replaces."""
        import tempfile

        from fishocp.io.folders import STAGING_MARKER, clean_stale

        if self.final is None:
            return
        clean_stale(self.final.parent)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.fishocp-tmp-{os.getpid()}-",
                                         dir=self.final.parent))
        (self.dir / STAGING_MARKER).write_text(json.dumps({"pid": os.getpid()}) + "\n",
                                               encoding="utf-8")

    def swap(self, complete: bool) -> None:
        """The staged study replaces the earlier one when ``complete`` (the user's own files
        in the earlier folder travel with it); otherwise it is removed and the earlier study
        stays as it was."""
        import shutil

        from fishocp.runtime import interrupt
        from fishocp.io.folders import STAGING_MARKER, own_files

        if self.final is None:
            return
        staged, final = self.dir, self.final
        if not complete:
            shutil.rmtree(staged, ignore_errors=True)
            self.dir, self.final = final, None
            return
        (staged / STAGING_MARKER).unlink(missing_ok=True)
        mine = own_files(final)
        for p in final.iterdir():
            if p.name not in mine and not (staged / p.name).exists():
                if p.is_dir():
                    shutil.copytree(p, staged / p.name, symlinks=True)
                else:
                    shutil.copy2(p, staged / p.name, follow_symlinks=False)
        aside = final.parent / f".{final.name}.fishocp-old-{os.getpid()}-{os.urandom(4).hex()}"
        with interrupt.deferred():
            os.replace(final, aside)
            os.replace(staged, final)
        shutil.rmtree(aside, ignore_errors=True)
        self.dir, self.final = final, None

    def start(self, description: dict) -> dict:
        """Create the folder (or take up the interrupted study in it); the rows already done
        by case index."""
        from fishocp.io.folders import MARKER, RUN_FILE
        from fishocp._version import __version__

        (self.dir / "cases").mkdir(parents=True, exist_ok=True)
        marker = self.dir / MARKER
        files = ["cases", f"{self.kind}.csv", f"{self.kind}.json", f"{self.kind}.png",
                 RUN_FILE]
        try:
            listed = json.loads(marker.read_text(encoding="utf-8")).get("files", [])
        except (OSError, ValueError, AttributeError):
            listed = None
        if listed is None or RUN_FILE not in listed:     # new, or written before run.json
            self._atomic(marker, json.dumps({"fishocp_version": __version__, "files": files},
                                            indent=1) + "\n")
        self.write_meta({**description, "status": "running"})
        return self.done()

    def previous_wall_time(self) -> float:
        """The wall time [s] of the earlier runs of this study (0 for a new one): its run.json
        (or, for a study written before, its description)."""
        from fishocp.io.folders import RUN_FILE

        for name in (RUN_FILE, f"{self.kind}.json"):
            try:
                meta = json.loads((self.dir / name).read_text(encoding="utf-8"))
                return float(meta.get("wall_time_total_s", meta.get("wall_time_s", 0.0)))
            except (OSError, ValueError, TypeError, AttributeError):
                continue
        return 0.0

    def done(self) -> dict:
        """The finished cases by index: each case file with its run file's timings."""
        rows = {}
        for f in sorted((self.dir / "cases").glob("*.json")):
            if f.name.endswith(".run.json"):
                continue
            try:
                rec = json.loads(f.read_text(encoding="utf-8"))
                rows[int(rec["index"])] = rec
            except (OSError, ValueError, KeyError, TypeError):
                continue        # a case file cut short is run again
            try:
                rec.update(json.loads(f.with_suffix(".run.json").read_text(encoding="utf-8")))
            except (OSError, ValueError, TypeError):
                pass            # its timings are gone (a clone): the row is the row
        return rows

    def record(self, index: int, values: dict, row: dict) -> None:
        """A finished case: its values and row in cases/NNNNN.json, where and how long it ran
        in cases/NNNNN.run.json (first: a case file is complete only with its timings
        written)."""
        from fishocp.io.jsonio import to_jsonable

        rec, run = _split_keys(to_jsonable({"index": index, "values": values, **row}),
                               CASE_RUN_KEYS)
        self._atomic(self.dir / "cases" / f"{index:05d}.run.json",
                     json.dumps(run, allow_nan=False) + "\n")
        self._atomic(self.dir / "cases" / f"{index:05d}.json",
                     json.dumps(rec, allow_nan=False) + "\n")

    def write_table(self, keys: list[str], n_cases: int) -> list[dict]:
        """Rewrite ``<kind>.csv`` from the case files: one row per finished case, in case
        order; the varied values under their dotted keys, then :attr:`columns`."""
        rows = [r for i, r in sorted(self.done().items()) if i < n_cases]
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["case", *keys, *self.columns])
        for r in rows:
            w.writerow([r["index"], *(_cell(r["values"].get(k)) for k in keys),
                        *(_cell(r.get(c)) for c in self.columns)])
        self._atomic(self.dir / f"{self.kind}.csv", buf.getvalue())
        return rows

    def write_meta(self, meta: dict) -> None:
        """The study's description in <kind>.json, its machine facts in run.json."""
        from fishocp.io.jsonio import to_jsonable

        from fishocp.io.folders import RUN_FILE

        meta, run = _split_keys(meta, STUDY_RUN_KEYS)
        if run:
            self._atomic(self.dir / RUN_FILE, json.dumps(to_jsonable(run), indent=2,
                                                         allow_nan=False) + "\n")
        self._atomic(self.dir / f"{self.kind}.json", json.dumps(
            to_jsonable({**meta, "fingerprint": self.fingerprint,
                         **({"identity": self.identity} if self.identity else {})}),
            indent=2, allow_nan=False) + "\n")

    @staticmethod
    def _atomic(path: Path, text: str) -> None:
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.10g}"
    if isinstance(v, str):
        return " ".join(v.split())            # one line per row
    return v


def fingerprint(*parts) -> str:
    from fishocp.io.jsonio import to_jsonable

    text = json.dumps(to_jsonable(list(parts)), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_fingerprint = fingerprint        # StudyFolder's argument of that name shadows it


def versions() -> dict:
    import casadi
    import dask
    import distributed
    import scipy

    from fishocp._version import __version__
    return {"fishocp": __version__, "casadi": casadi.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "dask": dask.__version__,
            "distributed": distributed.__version__,
            "python": sys.version.split()[0]}
