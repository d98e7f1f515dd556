"""What the commands write, written so that other tools read it: strict JSON, and the folder
made before the work that fills it."""

from __future__ import annotations

import math
import sys
from pathlib import Path


def json_ready(value):
    """`value` with each non-finite number as None, for `json.dumps(..., allow_nan=False)`: a
    metric that has no value (a run no longer than its transient has no steady state) is null,
    which every JSON reader takes, where Python's default NaN stops JSON.parse and jq."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def make_out_folder(out: Path, prog: str) -> bool:
    """Make `out` (and its parents) before the runs whose results go there, or say in one line
    why it cannot be made: afterwards, the runs would be lost to a traceback."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"{prog}: --out {out}: cannot make the folder ({exc.strerror})", file=sys.stderr)
        return False
    return True
