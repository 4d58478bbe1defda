"""The ``wavy-triangulation`` command line: one command, several subcommands.

Bad input gets one clear line on stderr naming what is wrong (exit code 2),
never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from . import __version__

Handler = Callable[[argparse.Namespace], int]


# name -> (module under wavy_triangulation.commands, one-line help); each module
# provides add_arguments(parser), run(args) and a docstring shown by --help
COMMANDS = {
    'describe-rig': ('describe_rig', 'build the refractive cameras of a rig and report their geometry'),
    'simulate': ('simulate', 'render a wavy-water scenario into a recorded bag with ground truth'),
    'replay': ('replay', 'process a recorded bag offline into an output bag of estimates'),
    'report': ('report', 'summary table and plots of an output bag, with errors against ground truth'),
    'learn-distortion': ('learn_distortion', 'learn each camera\'s Sigma_x from a bag of a static scene'),
    'run': ('run', 'start the live triangulation node with a parameter file'),
    'play': ('play', 'publish a recorded bag to its topics in real time'),
    'calibrate': ('calibrate', 'calibrate the cameras\' flat ports and the rig from checkerboard views'),
}


def _add_command(sub: argparse._SubParsersAction, name: str, module_name: str, help_text: str) -> None:
    module = importlib.import_module(f'.commands.{module_name}', __package__)
    parser = sub.add_parser(name, help=help_text, description=module.__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    parser.set_defaults(handler=module.run)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog='wavy-triangulation',
        description='Stochastic triangulation of airborne points seen by a submerged '
        'camera rig through a wavy water surface.',
    )
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in COMMANDS.items():
        _add_command(sub, name, module_name, help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wavy-triangulation`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, 'handler', None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        return handler(args)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f'wavy-triangulation {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
