"""The hooks of dqtool's plugin contract: every hook a plugin can implement, one docstring each.

The other half of the contract is :mod:`dqtool.extension`, everything of dqtool an implementation may use (the
classes named below, the job and option helpers, output memory, axis parsing); a plugin imports nothing else.
Registry hooks receive a ``register`` callback; the host names, validates and de-duplicates what is registered.
Built-in features are registered through these same hooks (``dqtool.plugins.DEFAULT_PLUGINS``).
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("dqtool")


@hookspec
def register_skinning_methods(register):
    """Register skinning methods.

    Call ``register(method)`` once per method, where ``method`` is a :class:`dqtool.extension.SkinningMethod`:
    it has a unique ``name`` (what ``--method`` takes), a one-line ``description``, a tuple of
    :class:`dqtool.extension.Param` describing its options, and ``deform(job, **options)`` returning
    :class:`dqtool.extension.Deformed`.
    """


@hookspec
def register_readers(register):
    """Register file readers.

    Call ``register(suffixes, read, name=...)``: ``suffixes`` a tuple like ``(".gltf", ".glb")``, ``read(path)``
    returning a :class:`dqtool.extension.Asset` or raising :class:`dqtool.extension.InputError`.

    A reader may also take, by keyword, ``options`` (a :class:`dqtool.io.options.ReadOptions`: whether references
    may leave the asset's folder, the memory ceiling, ``lenient`` for ``validate``) and ``diagnostics`` (a
    :class:`dqtool.io.options.Diagnostics` to ``warn(line)`` into); each is passed only to a reader whose signature
    names it.  A reader taking only ``path`` keeps working: its ``asset.passthrough["warnings"]`` lines, if any,
    are copied into the command's collector.
    """


@hookspec
def register_writers(register):
    """Register file writers.

    Call ``register(suffixes, write, name=...)``: ``write(asset, path, **options)`` writes the asset to ``path``.
    ``options`` are what the command asks of any writer (``bake`` passes ``sparse`` and ``quantize_targets``);
    ignore those that mean nothing to your format.  ``destination`` (the final path) and ``diagnostics`` (a
    :class:`dqtool.io.options.Diagnostics` to ``warn(line)`` what the file cannot keep) are offered to a writer that
    names them or takes ``**options``.  The host makes writing atomic: ``path`` carries the
    destination's name inside a temporary folder beside it, and every file the writer creates in that folder is
    renamed into place when it returns.
    """


@hookspec
def register_rules(register):
    """Register validation rules for ``dqtool validate``.

    Call ``register(rule)`` with a :class:`dqtool.extension.Rule`: a stable ``code`` (``DQ001``... for built-ins;
    use your own prefix), a ``name``, a default ``severity``, a ``summary``, a ``fix`` hint, and
    ``check(context)`` yielding :class:`dqtool.extension.Finding` objects.  A rule runs only when the file gave a
    model (``context.asset``); one with ``needs_model=False`` runs on what the reader found of the file
    (``context.problems``) even when it did not.
    """


@hookspec
def register_commands(cli):
    """Add click commands to the ``dqtool`` command group: ``cli`` is the :class:`click.Group`."""
