"""The configuration of ``dqtool validate``: ``[tool.dqtool.validate]`` in ``pyproject.toml`` or ``[validate]`` in
``dqtool.toml``, found by walking up from the asset (as ruff finds its settings).

In each folder from the asset's up to the root, ``dqtool.toml`` is read when present (it applies even without a
``[validate]`` table), else ``pyproject.toml`` when it has a ``[tool.dqtool.validate]`` table; the first found
applies, alone (no merging of several files).  ``--config FILE`` names the file instead, ``--isolated`` reads
none.  Keys (:data:`KEYS`): ``select``, ``extend-select``, ``ignore``, ``per-file-ignores`` (glob -> codes),
``severity`` (code -> level), ``axis``, ``order``, ``tolerance``, ``max-findings-per-rule``, ``max-influences``,
``target``, ``method``, ``fixable`` (rules whose repair ``--fix`` makes only when asked: DQ003, by turning the
joint frames as ``dqtool align`` does).  A wrong key or value is a :class:`ConfigError` naming the file and the line: TOML readers give no
line numbers, so the line is found by scanning the file's text for the table header and then the key (or the
offending string) after it.

Rule codes are checked against the rules that exist when the settings are resolved (:func:`resolve`), with the
command line's options on top: ``--select`` replaces the file's ``select`` and ``extend-select`` (the file's
``ignore`` entries stay, except those a ``--select`` entry names as specifically or more: ``--select DQ011``
runs an ignored DQ011, ``--select DQ`` does not); ``--ignore`` adds to the file's ``ignore``;
``per-file-ignores`` always apply; every other option given on the command line wins over the file's.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import UsageError
from .rules import AXES, DEFAULT_TOLERANCE_DEG, ORDERS, Rule, Severity

PYPROJECT = "pyproject.toml"
DQTOOL_TOML = "dqtool.toml"
TABLES = {PYPROJECT: ("tool", "dqtool", "validate"), DQTOOL_TOML: ("validate",)}
TARGETS = ("three", "babylon", "unity", "unreal", "godot")
METHODS = ("lbs", "dqs", "dqs-bc")
KEYS = (
    "select",
    "extend-select",
    "ignore",
    "per-file-ignores",
    "severity",
    "axis",
    "order",
    "tolerance",
    "max-findings-per-rule",
    "max-influences",
    "target",
    "method",
    "fixable",
)
# Rules whose repair changes more than --fix does by default, and run only when the configuration lists them in
# ``fixable``: DQ003 (dqtool align turns the joint frames).
OPT_IN_FIXES = ("DQ003",)
# The settings a run uses when neither the file nor the command line gives them.
DEFAULTS: dict[str, Any] = {
    "select": None,
    "extend-select": [],
    "ignore": [],
    "per-file-ignores": {},
    "severity": {},
    "axis": "auto",
    "order": "depth",
    "tolerance": DEFAULT_TOLERANCE_DEG,
    "max-findings-per-rule": 10,
    "max-influences": None,
    "target": None,
    "method": "dqs-bc",
    "fixable": [],
}


class ConfigError(UsageError):
    """A configuration file with an unknown key, a wrong value or an unknown rule code (``FILE:LINE: ...``)."""

    def __init__(self, message: str, path: Path, line: int | None):
        super().__init__(message, f"{path}:{line}" if line else str(path))
        self.line = line


@dataclass
class ConfigFile:
    """One configuration file's ``validate`` table.

    Attributes:
        path: the file.
        values: the table's keys and values, as TOML gave them.
        text: the file's text (to find a key's line).
    """

    path: Path
    values: dict[str, Any]
    text: str = field(repr=False, default="")

    @property
    def table_name(self) -> str:
        return ".".join(TABLES.get(self.path.name, TABLES[DQTOOL_TOML]))

    def line_of(self, key: str, needle: str | None = None) -> int | None:
        """The 1-based line of ``key`` in the table (or of ``needle``, a string value, from the key on)."""
        lines = self.text.splitlines()
        start = _table_line(lines, self.table_name)
        key_pattern = re.compile(rf"""^\s*(?:{re.escape(key)}|"{re.escape(key)}"|'{re.escape(key)}')\s*[=.]""")
        for i in range(start, len(lines)):
            if key_pattern.match(lines[i]) or (i > start and _header_of(lines[i]) == f"{self.table_name}.{key}"):
                if needle is None:
                    return i + 1
                for k in range(i, len(lines)):
                    if re.search(rf"""["']{re.escape(needle)}["']""", lines[k]):
                        return k + 1
                return i + 1
        return start + 1 if start or lines else None

    def error(self, message: str, key: str, needle: str | None = None) -> ConfigError:
        return ConfigError(message, self.path, self.line_of(key, needle))


def _header_of(line: str) -> str | None:
    match = re.match(r"^\s*\[\s*([^\[\]]+?)\s*\]", line)
    return re.sub(r"\s*\.\s*", ".", match.group(1)).replace('"', "") if match else None


def _table_line(lines: list[str], table: str) -> int:
    """The 0-based line of ``[table]`` (0 when the table is implicit or top level)."""
    for i, line in enumerate(lines):
        if _header_of(line) == table:
            return i
    return 0


def read_config(path: str | Path) -> ConfigFile:
    """The ``validate`` table of ``path`` (``pyproject.toml``: ``[tool.dqtool.validate]``; any other name:
    ``[validate]``), empty when the file has none.

    Raises:
        ConfigError: the file cannot be read or is not TOML (with the line TOML reports).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read the configuration: {error}", path, None) from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        line = re.search(r"line (\d+)", str(error))
        at = int(line.group(1)) if line else (len(text.splitlines()) if "end of document" in str(error) else None)
        raise ConfigError(f"not valid TOML: {error}", path, at) from None
    table: Any = document
    for part in TABLES.get(path.name, TABLES[DQTOOL_TOML]):
        table = table.get(part, {}) if isinstance(table, dict) else {}
    config = ConfigFile(path, table if isinstance(table, dict) else {}, text)
    if not isinstance(table, dict):
        raise config.error(f"{config.table_name} must be a table", TABLES[DQTOOL_TOML][0])
    return config


def find_config(asset: str | Path) -> Path | None:
    """The configuration file that applies to ``asset``: walking up from its folder, the first ``dqtool.toml``,
    or ``pyproject.toml`` with a ``[tool.dqtool.validate]`` table; None when there is none."""
    folder = Path(asset).absolute().parent
    for directory in (folder, *folder.parents):
        candidate = directory / DQTOOL_TOML
        if candidate.is_file():
            return candidate
        candidate = directory / PYPROJECT
        if candidate.is_file() and _has_validate_table(candidate):
            return candidate
    return None


def _has_validate_table(path: Path) -> bool:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    if "dqtool" not in text:
        return False
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return True  # read_config then says what is wrong with it
    return isinstance(document.get("tool", {}).get("dqtool", {}).get("validate"), dict)


@dataclass
class Settings:
    """What one ``validate`` run uses for one asset, and where each value came from.

    Attributes:
        values: every key of :data:`KEYS` with its value (``select`` None: every rule).
        sources: per key, ``"default"``, ``"command line"`` or ``FILE:LINE``.
        config: the file that applied, or None.
        ignored_here: the codes ``per-file-ignores`` leaves out for this asset, and the glob that did.
    """

    values: dict[str, Any]
    sources: dict[str, str]
    config: Path | None = None
    ignored_here: dict[str, str] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def validate_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`dqtool.rig.validate.validate` these settings give."""
        select = self["select"]
        if select is not None or self["extend-select"]:
            select = list(select if select is not None else []) + list(self["extend-select"])
            if self["select"] is None:
                select = None  # extend-select on top of every rule adds nothing
        return {
            "axis": self["axis"],
            "order": self["order"],
            "select": select,
            "ignore": list(self["ignore"]) + list(self.ignored_here),
            "tolerance_deg": float(self["tolerance"]),
            "max_findings_per_rule": self["max-findings-per-rule"],
            "severity": dict(self["severity"]),
            "target": self["target"],
            "method": self["method"],
        }

    @property
    def max_influences(self) -> int | None:
        """What ``--fix`` limits the influences to: ``max-influences``, else the target runtime's count."""
        if self["max-influences"] is not None or self["target"] is None:
            return self["max-influences"]
        from .rules.targets import RUNTIMES

        return RUNTIMES[self["target"]].influences


def resolve(
    asset: str | Path,
    rules: dict[str, Rule],
    overrides: dict[str, Any] | None = None,
    config: str | Path | None = None,
    isolated: bool = False,
) -> Settings:
    """The settings for ``asset``: defaults, then the configuration file, then ``overrides`` (the command line's
    options that were given, by key of :data:`KEYS`).

    Args:
        asset: the asset's path (where the search for the file starts; what ``per-file-ignores`` globs match).
        rules: the rules that exist, by code (rule codes and prefixes are checked against them).
        overrides: the command line's values; None values are not given.
        config: a configuration file to use instead of searching.
        isolated: read no configuration file.

    Raises:
        ConfigError: the file has an unknown key, a wrong value or a code that matches no rule.
        UsageError: a command-line code matches no rule.
    """
    values, sources = dict(DEFAULTS), {key: "default" for key in KEYS}
    path = None if isolated else (Path(config) if config is not None else find_config(asset))
    ignored_here: dict[str, str] = {}
    if path is not None:
        file = read_config(path)
        for key, value in file.values.items():
            values[key] = _checked(file, key, value, rules)
            sources[key] = f"{path}:{file.line_of(key)}"
        ignored_here = _per_file_ignores(file, values["per-file-ignores"], asset)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if given.get("select") is not None:
        selected = _codes(given["select"])
        values["extend-select"], sources["extend-select"] = [], "command line (--select)"
        # the file's ignores stay, except those a --select entry names as specifically or more (ruff's rule)
        values["ignore"] = [i for i in values["ignore"] if not any(s.startswith(i) for s in selected)]
    for key, value in given.items():
        if key == "ignore":
            values[key] = list(values[key]) + _codes(value)
        else:
            values[key] = _codes(value) if key == "select" else value
        sources[key] = "command line"
    for key in ("select", "ignore"):
        _check_codes(_codes(given.get(key)), rules, None, key)
    return Settings(values, sources, path, ignored_here)


def _codes(value: Iterable[str] | str | None) -> list[str]:
    from .validate import parse_codes

    return parse_codes(value)


def _check_codes(codes: list[str], rules: dict[str, Rule], file: ConfigFile | None, key: str) -> None:
    for code in codes:
        if not any(known.upper().startswith(code) for known in rules):
            message = f"no rule matches {code!r} in {key!r} (rules: {', '.join(sorted(rules))})"
            if file is None:
                raise UsageError(message)
            raise file.error(message, key, code)


def _checked(file: ConfigFile, key: str, value: Any, rules: dict[str, Rule]) -> Any:
    """``value`` of ``key`` checked (and normalised: codes upper-case)."""
    if key not in KEYS:
        raise file.error(f"unknown key {key!r} in [{file.table_name}] (keys: {', '.join(KEYS)})", key)
    if key in ("select", "extend-select", "ignore"):
        codes = _string_list(file, key, value)
        _check_codes(codes, rules, file, key)
        return codes
    if key == "per-file-ignores":
        if not isinstance(value, dict):
            raise file.error("per-file-ignores must be a table of glob = [codes]", key)
        out = {}
        for glob, codes in value.items():
            out[glob] = _string_list(file, key, codes)
            _check_codes(out[glob], rules, file, key)
        return out
    if key == "severity":
        return _severities(file, value, rules)
    if key == "fixable":
        return _fixable(file, value, rules)
    if key == "axis" and value not in (*AXES, "auto"):
        raise file.error(f"axis must be one of {', '.join((*AXES, 'auto'))}, got {value!r}", key)
    if key == "order" and value not in ORDERS:
        raise file.error(f"order must be one of {', '.join(ORDERS)}, got {value!r}", key)
    if key == "method" and value not in METHODS:
        raise file.error(f"method must be one of {', '.join(METHODS)}, got {value!r}", key)
    if key == "target" and value not in TARGETS:
        raise file.error(f"target must be one of {', '.join(TARGETS)}, got {value!r}", key)
    if key == "tolerance" and (isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 180):
        raise file.error(f"tolerance must be an angle from 0 to 180 degrees, got {value!r}", key)
    if key in ("max-findings-per-rule", "max-influences") and (
        isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "max-findings-per-rule" else 1)
    ):
        least = "0 (no cap)" if key == "max-findings-per-rule" else "1"
        raise file.error(f"{key} must be a whole number from {least}, got {value!r}", key)
    return value


def _string_list(file: ConfigFile, key: str, value: Any) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise file.error(f"{key} must be a list of rule codes (strings), got {value!r}", key)
    return _codes(value)


def _fixable(file: ConfigFile, value: Any, rules: dict[str, Rule]) -> list[str]:
    codes = _string_list(file, "fixable", value)
    for code in codes:
        if code not in OPT_IN_FIXES and not (code in rules and rules[code].autofix):
            message = f"--fix has no repair for {code!r} (fixable takes {', '.join(OPT_IN_FIXES)})"
            raise file.error(message, "fixable", code)
    return codes


def _severities(file: ConfigFile, value: Any, rules: dict[str, Rule]) -> dict[str, Severity]:
    if not isinstance(value, dict):
        raise file.error('severity must be a table of CODE = "error" | "warning" | "info"', "severity")
    out = {}
    for code, level in value.items():
        if code.upper() not in rules:
            raise file.error(f"no rule {code!r} in 'severity' (rules: {', '.join(sorted(rules))})", "severity", code)
        if level not in tuple(Severity):
            levels = ", ".join(str(s) for s in Severity)
            raise file.error(f"severity of {code} must be one of {levels}, got {level!r}", "severity", code)
        out[code.upper()] = Severity(level)
    return out


def _per_file_ignores(file: ConfigFile, table: dict[str, list[str]], asset: str | Path) -> dict[str, str]:
    """``{code or prefix: glob}`` for the globs of ``table`` that match ``asset``.

    A glob holding a ``/`` matches the asset's path relative to the configuration file's folder (``**`` spans
    folders); one without matches the file name.
    """
    asset = Path(asset).absolute()
    try:
        relative = asset.relative_to(file.path.absolute().parent).as_posix()
    except ValueError:
        relative = asset.as_posix()
    out: dict[str, str] = {}
    for glob, codes in table.items():
        subject = relative if "/" in glob else asset.name
        if glob_regex(glob).fullmatch(subject):
            for code in codes:
                out.setdefault(code, glob)
    return out


def glob_regex(glob: str) -> re.Pattern:
    """A compiled regex for a path glob: ``**/`` any folders (or none), ``*`` any run within a name, ``?`` one
    character, ``[...]`` a set."""
    out, i = [], 0
    while i < len(glob):
        if glob.startswith("**/", i):
            out.append("(?:.*/)?")
            i += 3
        elif glob.startswith("**", i):
            out.append(".*")
            i += 2
        elif glob[i] == "*":
            out.append("[^/]*")
            i += 1
        elif glob[i] == "?":
            out.append("[^/]")
            i += 1
        elif glob[i] == "[" and "]" in glob[i + 1 :]:
            end = glob.index("]", i + 1)
            out.append("[" + glob[i + 1 : end].replace("!", "^", 1) + "]")
            i = end + 1
        else:
            out.append(re.escape(glob[i]))
            i += 1
    return re.compile("".join(out))


def settings_dict(settings: Settings, asset: str | Path) -> dict[str, Any]:
    """``--show-config --format json``: per key its value and source, the file, what per-file-ignores leave out."""
    return {
        "asset": str(asset),
        "config": str(settings.config) if settings.config else None,
        "settings": {key: {"value": _plain(settings.values[key]), "source": settings.sources[key]} for key in KEYS},
        "ignored_here": settings.ignored_here,
    }


def describe_settings(settings: Settings, asset: str | Path) -> list[str]:
    """``--show-config``: one line per key, ``key = value  (source)``, then what per-file-ignores leave out."""
    found = f"from {settings.config}" if settings.config else "no configuration file"
    lines = [f"{asset}: {found}"]
    width = max(len(key) for key in KEYS)
    for key in KEYS:
        value = settings.values[key]
        shown = "every rule" if key == "select" and value is None else _toml(_plain(value))
        lines.append(f"  {key:<{width}} = {shown}  ({settings.sources[key]})")
    for code, glob in settings.ignored_here.items():
        lines.append(f"  {code} is ignored for this asset by per-file-ignores {glob!r}")
    return lines


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return str(value) if isinstance(value, Severity) else value


def _toml(value: Any) -> str:
    if value is None:
        return "(none)"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + "}"
    return str(value).lower() if isinstance(value, bool) else str(value)
