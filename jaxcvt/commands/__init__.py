"""Sub-commands of the ``jaxcvt`` CLI, one module each.

Each module defines ``register(subparsers)`` that adds its parser(s) and sets
``func=handler`` with ``handler(args) -> int``. Modules are imported one by one by
:mod:`jaxcvt.cli`, so an optional dependency missing for one command cannot break the
others. Handlers only parse arguments and call the library.
"""

#: Command modules, in the order their commands appear in ``jaxcvt --help``.
COMMAND_MODULES = (
    "jaxcvt.commands.maps",
    "jaxcvt.commands.nets",
    "jaxcvt.commands.tables",
    "jaxcvt.commands.decode",
    "jaxcvt.commands.simulate",
    "jaxcvt.commands.drawbar",
    "jaxcvt.commands.validate",
    "jaxcvt.commands.map",
    "jaxcvt.commands.modes",
    "jaxcvt.commands.live",
    "jaxcvt.commands.replay",
    "jaxcvt.commands.calibrate",
)
