"""dqtool's extension API: everything of dqtool a plugin's methods, readers, writers, rules and commands may use.

A plugin implements the hooks of :mod:`dqtool.hookspecs` with ``@dqtool.hookimpl`` and imports the rest from
here, and only from here: these names keep their meaning across releases, while the modules they live in are
dqtool's own to rearrange (``tests/test_plugin_imports.py`` fails when a plugin in this repository imports any
other module of dqtool).  The implementations stay in their modules; this module only names them.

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

from .animation import model_size
from .errors import DqtoolError, InputError, InputErrors, PluginError, UsageError
from .io.files import load, save
from .model import (
    AXES,
    RADIUS_ATTRIBUTE,
    Animation,
    Asset,
    Channel,
    Instance,
    Mesh,
    Nodes,
    Primitive,
    Skin,
    hierarchy_depth,
)
from .rig.rules import Finding, Rule, Severity, ValidationContext
from .skinning.base import (
    OUTPUTS,
    Deformed,
    OutputPool,
    Param,
    SkinningJob,
    SkinningMethod,
    check_job,
    check_options,
    empty_outputs,
    give_back,
    job_influences,
    output_array,
    top_joint,
)
from .skinning.dqs import dqs, joint_dual_quaternions
from .skinning.lbs import lbs
from .skinning.limbs import (
    AUTO,
    UnknownAxis,
    axis_name,
    check_axis,
    detect_asset_axis,
    detect_skin_axis,
    parse_axis,
    resolve_axis,
)
from .skinning.pipeline import skinned_primitives
from .skinning.radii import bone_segments

__all__ = [
    "AUTO",
    "AXES",
    "OUTPUTS",
    "RADIUS_ATTRIBUTE",
    "Animation",
    "Asset",
    "Channel",
    "Deformed",
    "DqtoolError",
    "Finding",
    "InputError",
    "InputErrors",
    "Instance",
    "Mesh",
    "Nodes",
    "OutputPool",
    "Param",
    "PluginError",
    "Primitive",
    "Rule",
    "Severity",
    "Skin",
    "SkinningJob",
    "SkinningMethod",
    "UnknownAxis",
    "UsageError",
    "ValidationContext",
    "axis_name",
    "bone_segments",
    "check_axis",
    "check_job",
    "check_options",
    "detect_asset_axis",
    "detect_skin_axis",
    "dqs",
    "empty_outputs",
    "give_back",
    "hierarchy_depth",
    "job_influences",
    "joint_dual_quaternions",
    "lbs",
    "load",
    "model_size",
    "output_array",
    "parse_axis",
    "resolve_axis",
    "save",
    "skinned_primitives",
    "top_joint",
]
