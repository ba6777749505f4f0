"""What one dqtool run did, and whether that keeps the hostile-input contract (one line, exit 2, no hang, no crash, no outside read).

Good outcomes: ``ok`` (exit 0 or 1, every stderr line dqtool's own) and ``refused`` (exit 2, one stderr line
``dqtool: FILE: ...`` naming a file of the case). Everything else is a finding, in this order of precedence (a run
is counted under its first): hang, kill, read-outside, traceback, internal-error, wrong-exit-code, input-modified,
output-on-refusal, multi-line-stderr, raw-warning, unnamed-file, python-internals.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

GOOD = ("ok", "refused")
BAD = (
    "hang",
    "kill",
    "read-outside",
    "traceback",
    "internal-error",
    "wrong-exit-code",
    "input-modified",
    "output-on-refusal",
    "multi-line-stderr",
    "raw-warning",
    "unnamed-file",
    "python-internals",
)
PYTHON_INTERNALS = re.compile(
    r"object has no attribute|object is not (subscriptable|iterable|callable)|unhashable type|"
    r"\b(KeyError|IndexError|TypeError|ValueError|AttributeError|ZeroDivisionError|OverflowError|"
    r"RecursionError|MemoryError|LinAlgError|UnicodeDecodeError)\b|NoneType|not supported between instances|"
    r"invalid literal for int|could not convert string to float|list index out of range"
)

# A raw Python warning ("file.py:12: RuntimeWarning: ...") or a usd-core/TF diagnostic, not one of dqtool's lines.
RAW_DIAGNOSTIC = re.compile(
    r"^\S+:\d+: \w*Warning: |^\s*(Warning|Error|Coding Error|Runtime Error|Fatal Error|"
    r"Failed verification)( in |: )|^\s+\S.*\bfile .* line \d+|"
    r"^(?!dqtool: ).*\b[Ee]rror\b|usd-core: \S+\.py:\d+: \w*Warning",
    re.M,
)


@dataclass
class Run:
    """The raw facts of one run: exit code (negative: the signal that ended it), output, and what was watched."""

    code: int
    stdout: str
    stderr: str
    seconds: float
    timed_out: bool = False
    outside: list[str] = field(default_factory=list)  # files opened outside the case folder
    outputs_on_refusal: list[str] = field(default_factory=list)
    inputs_changed: list[str] = field(default_factory=list)


def problems(run: Run, named: str, several_lines_ok: bool = False) -> list[str]:
    """Every contract breach of ``run`` (empty: a good outcome), most serious first.

    Args:
        named: a refusal's line must contain this (the case folder's path: any file of the case will do).
        several_lines_ok: readers that report every problem of a file at once (measurement and profile YAML)
            may print several refusal lines, each naming the file.
    """
    found = []
    lines = run.stderr.strip().splitlines()
    if run.timed_out:
        found.append("hang")
    elif run.code < 0 or run.code >= 128 or "MemoryError" in run.stderr:
        found.append("kill")
    if run.outside:
        found.append("read-outside")
    if "Traceback (most recent call last)" in run.stderr:
        found.append("traceback")
    if "internal error" in run.stderr:
        found.append("internal-error")
    if not run.timed_out and run.code not in (0, 1, 2) and 0 <= run.code < 128:
        found.append("wrong-exit-code")
    if run.inputs_changed:
        found.append("input-modified")
    refused = run.code == 2 and not run.timed_out
    naming = [line for line in lines if line.startswith("dqtool: ") and named in line]
    if refused and run.outputs_on_refusal:
        found.append("output-on-refusal")
    if refused and (len(lines) - len(naming) > (0 if naming else 1) or (len(naming) > 1 and not several_lines_ok)):
        found.append("multi-line-stderr")
    if RAW_DIAGNOSTIC.search(run.stderr):
        found.append("raw-warning")
    if refused and lines and not naming:
        found.append("unnamed-file")
    if refused and PYTHON_INTERNALS.search(run.stderr) and "internal-error" not in found:
        found.append("python-internals")
    return found


def outcome(run: Run, named: str, several_lines_ok: bool = False) -> str:
    found = problems(run, named, several_lines_ok)
    if found:
        return found[0]
    return "refused" if run.code == 2 else "ok"


def shape(message: str, root: str) -> str:
    """A message with the case's paths, numbers and quoted names replaced: failures that differ only there are one."""
    lines = [line for line in message.strip().splitlines() if line.strip()]
    first = next(
        (line for line in lines if "internal error" in line),
        next((line for line in lines if root in line), lines[0] if lines else ""),
    )
    first = first.replace(root, "CASE")
    first = re.sub(r"'[^']*'|\"[^\"]*\"", "'…'", first)
    first = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "N", first)
    return first[:160]
