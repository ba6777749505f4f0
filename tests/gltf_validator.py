"""The Khronos glTF-Validator as a test oracle (runs ``tests/validate_gltf.mjs`` with node).

``validate(path)`` returns the validator's report as a dict (``report["issues"]["numErrors"]`` etc.);
``validate_many(paths)`` validates several files in one node process (the validator takes ~0.5 s to start).
A rejected validation promise or a non-zero exit raises :class:`ValidatorFailed`.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
SCRIPT = REPO_ROOT / "tests" / "validate_gltf.mjs"
VALIDATOR_PACKAGE = REPO_ROOT / "node_modules" / "gltf-validator"


class ValidatorFailed(RuntimeError):
    """The validator could not run or rejected the input outright."""


def validator_available() -> bool:
    """True when node and the npm package ``gltf-validator`` are installed."""
    return shutil.which("node") is not None and (VALIDATOR_PACKAGE / "package.json").is_file()


def validate_many(paths: list[str | Path], timeout: float = 120.0) -> list[dict]:
    """Validator reports, one dict per file, in order."""
    command = ["node", str(SCRIPT), *(str(Path(p).resolve()) for p in paths)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=REPO_ROOT)
    if done.returncode != 0:
        raise ValidatorFailed(f"validator exited {done.returncode}: {done.stderr.strip()}")
    try:
        reports = json.loads(done.stdout)
    except json.JSONDecodeError as exc:
        raise ValidatorFailed(f"validator printed no JSON report: {exc}") from exc
    if len(reports) != len(paths):
        raise ValidatorFailed(f"validator returned {len(reports)} reports for {len(paths)} files")
    return reports


def validate(path: str | Path) -> dict:
    """The validator's report for one file."""
    return validate_many([path])[0]


def errors(report: dict) -> list[str]:
    """``"CODE at POINTER: message"`` for every error-severity issue (severity 0) of a report."""
    return [
        f"{m['code']} at {m.get('pointer', '')}: {m['message']}"
        for m in report["issues"]["messages"]
        if m["severity"] == 0
    ]
