"""The built-in skinning methods: ``lbs``, ``dqs`` and ``dqs-bc``, registered like any plugin's."""

from __future__ import annotations

from dqtool import hookimpl


@hookimpl
def register_skinning_methods(register):
    from ..skinning.compensation import BulgeCompensatedDqs
    from ..skinning.dqs import DualQuaternionSkinning
    from ..skinning.lbs import LinearBlendSkinning

    register(LinearBlendSkinning())
    register(DualQuaternionSkinning())
    register(BulgeCompensatedDqs())
