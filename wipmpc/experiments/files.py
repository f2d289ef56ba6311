"""Atomic writes of result files, the records already in a results folder, Markdown table cells."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from wipmpc.disturbances import DIRECTIONS
from wipmpc.summary import jsonable

PLANTS = ("reduced", "mujoco")
PUSH_DIRECTIONS = ("random", "forward_backward", "any", *DIRECTIONS)
_RUN_FILE = "run-{:05d}.json"


def markdown_cell(text: str) -> str:
    """``text`` for a Markdown table cell: pipes escaped, line breaks as spaces (either split the row)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def write_json_atomic(path: Path, data: Any) -> None:
    """Writes JSON to a temporary file in the same folder, then renames it over ``path``."""
    write_text_atomic(path, json.dumps(jsonable(data), indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_text_atomic(path: Path, text: str) -> None:
    """Writes text so that ``path`` is either absent, the old file or the whole new one."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def run_records(runs_dir: Path) -> dict[int, dict[str, Any]]:
    """Every readable run record in ``runs_dir`` by index.

    An unreadable file cannot happen with atomic writes; it is skipped (a campaign runs it again).
    """
    records: dict[int, dict[str, Any]] = {}
    for path in sorted(runs_dir.glob("run-*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):  # unreadable, not UTF-8, not JSON
            continue
        if isinstance(record, dict) and isinstance(record.get("index"), int):
            records[record["index"]] = record
    return records


def load_done(runs_dir: Path, fingerprint: str) -> dict[int, dict[str, Any]]:
    """The records of the campaign ``fingerprint`` already in ``runs_dir`` (leftover temporary files are removed)."""
    if not runs_dir.is_dir():
        return {}
    for tmp in runs_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    return {i: r for i, r in run_records(runs_dir).items() if r.get("fingerprint") == fingerprint}
