"""The built-in skinning methods: ``lbs``, ``dqs``, ``dqs-bc``, ``dqs-bcx`` and ``dqs-tube``, registered like any plugin's."""

from __future__ import annotations

from dqtool import hookimpl


@hookimpl
def register_skinning_methods(register):
    from ..skinning.compensation import BulgeCompensatedDqs
    from ..skinning.compensation_x import ExtendedCompensatedDqs
    from ..skinning.dqs import DualQuaternionSkinning
    from ..skinning.lbs import LinearBlendSkinning
    from ..skinning.tube import TubeDqs

    register(LinearBlendSkinning())
    register(DualQuaternionSkinning())
    register(BulgeCompensatedDqs())
    register(ExtendedCompensatedDqs())
    register(TubeDqs())
