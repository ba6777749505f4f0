"""Built-in validation rules (method.md section 4), registered like any plugin's."""

from __future__ import annotations

from dqtool import hookimpl


@hookimpl
def register_rules(register):
    from dqtool.rig.rules import all_rules

    for rule in all_rules():
        register(rule)
