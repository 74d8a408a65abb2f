"""The ``navsofe`` command line: one module per subcommand, each with ``register`` (its argparse
sub-parser) and its entry function; user errors end in one line and exit status 2.
Public name: :func:`build_parser` (the ``navsofe`` entry point is
``navsofe.cli.main:main``, not exported here because it shares its module's name).
"""

from __future__ import annotations

from navsofe._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "main": ("build_parser",),
})
