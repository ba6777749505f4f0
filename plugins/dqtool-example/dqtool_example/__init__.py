"""Example dqtool plugin: a method, a rule and a command, each through its hook."""

from __future__ import annotations

from collections import Counter

import click
import numpy as np

import dqtool
from dqtool.extension import Deformed, Finding, Rule, SkinningJob, hierarchy_depth, load


class RigidSkinning:
    """Each vertex moves rigidly with its top-weighted joint."""

    name = "rigid"
    description = "every vertex follows only its top-weighted joint (example plugin)"
    params = ()

    def deform(self, job: SkinningJob) -> Deformed:
        top = job.joints[np.arange(len(job.joints)), np.argmax(job.weights, axis=1)]  # (N,)
        matrices = job.skin_matrices[:, top]  # (F, N, 4, 4)
        positions = np.broadcast_to(job.positions, (job.frame_count,) + job.positions.shape[-2:])
        moved = np.einsum("fnij,fnj->fni", matrices[..., :3, :3], positions) + matrices[..., :3, 3]
        normals = None
        if job.normals is not None:
            normals = np.einsum("fnij,fnj->fni", matrices[..., :3, :3], np.broadcast_to(job.normals, positions.shape))
            normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        return Deformed(positions=moved, normals=normals)


def duplicate_joint_names(context):
    """Yield a finding for every (non-empty) joint name used more than once in a skin."""
    asset = context.asset
    for s, skin in enumerate(asset.skins):
        for name, count in Counter(skin.joint_names(asset.nodes)).items():
            if count > 1 and name:
                yield Finding(message=f"skin {s}: joint name {name!r} is used {count} times", skin=s, name=name)


DUPLICATE_JOINT_NAMES = Rule(
    code="EX001",
    name="duplicate-joint-names",
    severity="warning",
    summary="two joints of a skin share a name",
    fix="rename the joints in your DCC tool (USD and many importers need unique names)",
    check=duplicate_joint_names,
)


@dqtool.hookimpl
def register_skinning_methods(register):
    register(RigidSkinning())


@dqtool.hookimpl
def register_rules(register):
    register(DUPLICATE_JOINT_NAMES)


@click.command(name="joints")
@click.argument("asset", type=click.Path(dir_okay=False))
def joints_command(asset):
    """Print one line per joint: index, depth, name."""
    loaded = load(asset)
    for s, skin in enumerate(loaded.skins):
        depth = hierarchy_depth(skin.joint_parents(loaded.nodes))
        for j, name in enumerate(skin.joint_names(loaded.nodes)):
            click.echo(f"{s}:{j} {depth[j]} {name}")


@dqtool.hookimpl
def register_commands(cli):
    cli.add_command(joints_command)
