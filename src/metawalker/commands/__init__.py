"""The ``metawalker`` command line's commands: one module per group, each command a ``cmd_*``
function and a ``register_*`` of its options; :mod:`metawalker.cli` puts them together."""
