"""What the runtime and the method an asset is for need (DQ016 influences per runtime, DQ017 USD skinning method).

DQ016 runs with ``--target`` (or ``target`` in the configuration); DQ017 on USD skins, against ``--method``
(default ``dqs-bc``).  Each runtime's limit is what its documentation (or loader) states, linked in
:data:`RUNTIMES`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .core import Finding, Rule, Severity, ValidationContext
from .weights import influences_beyond


@dataclass(frozen=True)
class Runtime:
    """A runtime's skinning limit: ``influences`` per vertex, what it does past it (``note``) and the source."""

    name: str
    influences: int
    note: str
    link: str


RUNTIMES = {
    "three": Runtime(
        "three.js",
        4,
        "GLTFLoader skins with JOINTS_0/WEIGHTS_0 only",
        "https://github.com/mrdoob/three.js/issues/26137",
    ),
    "babylon": Runtime(
        "Babylon.js",
        8,
        "matricesIndices plus matricesIndicesExtra: 8 influences",
        "https://doc.babylonjs.com/features/featuresDeepDive/mesh/bonesSkeletons",
    ),
    "unity": Runtime(
        "Unity",
        4,
        "QualitySettings.skinWeights defaults to Four Bones (Unlimited must be chosen per project)",
        "https://docs.unity3d.com/ScriptReference/QualitySettings-skinWeights.html",
    ),
    "unreal": Runtime(
        "Unreal Engine",
        8,
        "8 influences unless the project raises its bone influence limit",
        "https://dev.epicgames.com/documentation/unreal-engine/API/Plugins/InterchangePipelines/"
        "UInterchangeGenericMeshPipeline/BoneInfluenceLim-",
    ),
    "godot": Runtime(
        "Godot 4",
        8,
        "meshes carry 4 bone weights, or 8 with ARRAY_FLAG_USE_8_BONE_WEIGHTS",
        "https://docs.godotengine.org/en/stable/classes/class_mesh.html",
    ),
}
# USD's skel:skinningMethod for each dqtool method family.
USD_SKINNING_METHODS = {"lbs": "classicLinear", "dqs": "dualQuaternion", "dqs-bc": "dualQuaternion"}


def check_target_influences(context: ValidationContext) -> Iterator[Finding]:
    """DQ016: no vertex has more weighted influences than the ``--target`` runtime skins."""
    if context.target is None:
        return
    runtime = RUNTIMES[context.target]
    for item in context.weighted_primitives:
        _, weights = item.weights()
        used, dropped = influences_beyond(weights, runtime.influences)
        many = used > runtime.influences
        if not many.any():
            continue
        worst = int(np.argmax(dropped))
        yield Finding(
            f"{context.primitive_label(item)}: {int(many.sum())} of {len(used)} vertices have more than the "
            f"{runtime.influences} influences {runtime.name} skins (up to {int(used.max())}; {runtime.note}); "
            f"it drops up to {dropped[worst]:.3f} of a vertex's weight (vertex {worst}); see {runtime.link}",
            fix=f"dqtool validate ASSET --fix -o OUT --max-influences {runtime.influences}",
            vertex=worst,
            data={
                "target": context.target,
                "limit": runtime.influences,
                "count": int(many.sum()),
                "max_influences": int(used.max()),
                "max_dropped_weight": float(dropped[worst]),
                "link": runtime.link,
            },
            **item.location(),
        )


TARGET_INFLUENCES = Rule(
    "DQ016",
    "target-influences",
    Severity.WARNING,
    "vertices have more influences than the target runtime skins",
    "limit the influences to the runtime's count (dqtool validate --fix --max-influences N, or the DCC tool)",
    check_target_influences,
    help=(
        "A runtime skins a fixed number of influences per vertex and drops (or never reads) the rest, so the "
        "vertex moves with less than its whole weight. Checked only with --target (three, babylon, unity, "
        "unreal, godot) or `target` in the configuration, against each engine's documented limit: three.js 4 "
        "(GLTFLoader reads JOINTS_0/WEIGHTS_0), Babylon.js 8, Unity 4 (the default Skin Weights setting), "
        "Unreal Engine 8, Godot 4 8."
    ),
    example=(
        "an 8-influence character checked with --target three: `mesh 0 primitive 0: 300 of 300 vertices have "
        "more than the 4 influences three.js skins (up to 8; GLTFLoader skins with JOINTS_0/WEIGHTS_0 only); ...`."
    ),
    autofix=(
        "with --target and no --max-influences, `--fix` limits the influences to the target's count (the N "
        "largest weights, renormalised) and reports the pose change."
    ),
)


def check_usd_skinning_method(context: ValidationContext) -> Iterator[Finding]:
    """DQ017: a USD skin's ``skel:skinningMethod`` is the one the asset is baked for (``--method``)."""
    wanted = USD_SKINNING_METHODS.get(context.method)
    if wanted is None:
        return
    for item in context.skinned_primitives:
        authored = item.primitive.extras.get("usd:skinningMethod")
        if authored is None or authored == wanted:
            continue
        yield Finding(
            f"{context.primitive_label(item)}: skel:skinningMethod is {authored!r} but the asset is baked for "
            f"{context.method} ({wanted!r}): UsdSkel and the runtimes that follow it skin it the other way",
            data={"skinning_method": authored, "expected": wanted, "method": context.method},
            **item.location(),
        )


USD_SKINNING_METHOD = Rule(
    "DQ017",
    "usd-skinning-method",
    Severity.WARNING,
    "a USD skin's skel:skinningMethod disagrees with the method the asset is baked for",
    'author primvars:skel:skinningMethod = "dualQuaternion" for dqs/dqs-bc ("classicLinear" for lbs)',
    check_usd_skinning_method,
    help=(
        "UsdSkel reads primvars:skel:skinningMethod (classicLinear when unauthored) to skin a mesh: an asset "
        "whose weights and radii are prepared for dual quaternion skinning but left at classicLinear shows the "
        "candy-wrapper and volume loss it was made to avoid. The method the asset is for is --method (default "
        "dqs-bc) or `method` in the configuration; glTF has no such attribute and is not checked."
    ),
    example=(
        "a USD character exported without the attribute, validated for dqs-bc: `mesh 0 'Body' primitive 0: "
        "skel:skinningMethod is 'classicLinear' but the asset is baked for dqs-bc ('dualQuaternion') ...`."
    ),
)

RULES = (TARGET_INFLUENCES, USD_SKINNING_METHOD)
