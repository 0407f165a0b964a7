"""What a search found, kept for the next command on the same problem.

`fishocp check` then `fishocp solve` of one problem would run the same search twice: the
verdict of a search (its plan, as the NLP's solution, and its record) is kept here under the
problem's fingerprint, and the next `check` or `solve` of the same problem continues from it
(``solve`` then only goes on to the closest plan and writes).  The fingerprint covers
everything the search depends on: the problem's document, the files it reads (their
contents), the search's own options and fishocp's source code itself — any change is a new
search.

The entries are files of their own in ``$FISHOCP_CACHE`` (default
``$XDG_CACHE_HOME/fishocp/searches``, else ``~/.cache/fishocp/searches``), at most
:data:`MAX_ENTRIES` of them (the oldest go first); ``FISHOCP_CACHE=off`` keeps nothing.  An
entry that cannot be read is ignored: the search is made again.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

#: the entries kept at most (each a few hundred kB: the plan's variables)
MAX_ENTRIES = 64
#: the layout of an entry; another is not read
LAYOUT = 1


def folder() -> Path | None:
    """Where the entries are (None: ``FISHOCP_CACHE=off``)."""
    env = os.environ.get("FISHOCP_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("off", "0", "no", "") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fishocp" / "searches"


def _source_digest() -> str:
    """A digest of fishocp's own source (a new version of the code is a new search)."""
    h = hashlib.sha256()
    pkg = Path(__file__).parents[1]        # the whole package, fishocp/
    for p in sorted(pkg.rglob("*.py")):
        h.update(p.relative_to(pkg).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def fingerprint(problem, **options) -> str:
    """The fingerprint of a search of ``problem`` with ``options`` (those that change what it
    finds)."""
    doc = {"document": problem.raw, "files": problem.referenced_files(),
           "options": options, "source": _source_digest(), "layout": LAYOUT}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def load(key: str) -> dict | None:
    """The entry ``key`` (None: none, or unreadable)."""
    where = folder()
    if where is None:
        return None
    try:
        with open(where / f"{key}.json", encoding="utf-8") as fh:
            entry = json.load(fh)
        with np.load(where / f"{key}.npz") as z:
            entry["w"] = z["w"]
    except (OSError, ValueError, KeyError):
        return None
    return entry if entry.get("layout") == LAYOUT else None


def store(key: str, entry: dict, w) -> None:
    """Keep ``entry`` (JSON values) and the plan's variables ``w`` under ``key``; a failure
    to write (a read-only home, a full disk) only means the next search is made again."""
    where = folder()
    if where is None:
        return
    try:
        where.mkdir(parents=True, exist_ok=True)
        tmp = where / f".{key}.{os.getpid()}"
        np.savez(str(tmp) + ".npz", w=np.asarray(w, float))
        with open(str(tmp) + ".json", "w", encoding="utf-8") as fh:
            json.dump({**entry, "layout": LAYOUT}, fh, default=_plain)
        os.replace(str(tmp) + ".npz", where / f"{key}.npz")
        os.replace(str(tmp) + ".json", where / f"{key}.json")
        _prune(where)
    except OSError:
        pass


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return str(v)


def _prune(where: Path) -> None:
    entries = sorted(where.glob("*.json"), key=lambda p: p.stat().st_mtime)
    for p in entries[:max(0, len(entries) - MAX_ENTRIES)]:
        for q in (p, p.with_suffix(".npz")):
            try:
                q.unlink()
            except OSError:
                pass
