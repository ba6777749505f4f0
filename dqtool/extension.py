"""dqtool's extension API: everything of dqtool a plugin's methods, readers, writers, rules and commands may use.

A plugin implements the hooks of :mod:`dqtool.hookspecs` with ``@dqtool.hookimpl`` and imports the rest from
here, and only from here: these names keep their meaning across releases, while the modules they live in are
dqtool's own to rearrange (``tests/test_plugin_imports.py`` fails when a plugin in this repository imports any
other module of dqtool).  The implementations stay in their modules; this module only names them, and imports each name's module when
the name is first asked for: a plugin that takes only the errors and the job types does not pay at start-up
for the rules, the readers or the skinning pipeline.

- Errors: raise :class:`InputError` for a bad file, :class:`UsageError` for bad options; the CLI prints one line.
- The model: :class:`Asset` and its parts, what a reader returns and a writer receives.
- Skinning methods: the job and result (:class:`SkinningJob`, :class:`Deformed`, :class:`Param`); checking them
  (:func:`check_job`, :func:`job_influences`, :func:`check_options`); :func:`top_joint`; output memory
  (:func:`empty_outputs`, :func:`output_array`, lent by :data:`OUTPUTS` and given back with :func:`give_back`);
  dqtool's own methods to build on (:func:`lbs`, :func:`dqs`, :func:`joint_dual_quaternions`,
  :func:`bone_segments`).
- Limb axes, parsed and detected one way everywhere: :func:`parse_axis`, :func:`check_axis` (a Param parser),
  :func:`resolve_axis` (``auto`` per job), :func:`detect_skin_axis`, :func:`detect_asset_axis`.
- Rules: :class:`Rule`, :class:`Finding`, :class:`Severity` and the :class:`ValidationContext` a check receives.
- Commands: :func:`load` and :func:`save` an asset by its suffix, :func:`skinned_primitives` of an asset.

docs/plugins.md describes each with an example.
"""

from __future__ import annotations

from .lazy_names import lazy_names

_MODULES = {
    "dqtool.animation": ("model_size",),
    "dqtool.errors": ("DqtoolError", "InputError", "InputErrors", "PluginError", "UsageError"),
    "dqtool.io.files": ("load", "save"),
    "dqtool.model": (
        "AXES",
        "RADIUS_ATTRIBUTE",
        "Animation",
        "Asset",
        "Channel",
        "Instance",
        "Mesh",
        "Nodes",
        "Primitive",
        "Skin",
        "hierarchy_depth",
    ),
    "dqtool.rig.rules": ("Finding", "Rule", "Severity", "ValidationContext"),
    "dqtool.skinning.base": (
        "OUTPUTS",
        "Deformed",
        "OutputPool",
        "Param",
        "SkinningJob",
        "SkinningMethod",
        "check_job",
        "check_options",
        "empty_outputs",
        "give_back",
        "job_influences",
        "output_array",
        "top_joint",
    ),
    "dqtool.skinning.dqs": ("dqs", "joint_dual_quaternions"),
    "dqtool.skinning.lbs": ("lbs",),
    "dqtool.skinning.limbs": (
        "AUTO",
        "UnknownAxis",
        "axis_name",
        "check_axis",
        "detect_asset_axis",
        "detect_skin_axis",
        "parse_axis",
        "resolve_axis",
    ),
    "dqtool.skinning.pipeline": ("skinned_primitives",),
    "dqtool.skinning.radii": ("bone_segments",),
}
"""Where each name lives: module -> the names of it this API offers."""

_MODULE_OF = {name: module for module, names in _MODULES.items() for name in names}

__all__ = sorted(_MODULE_OF)


__getattr__, __dir__ = lazy_names(__name__, _MODULE_OF)
