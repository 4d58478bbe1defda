"""The ``wavy-triangulation`` command line: one command, several subcommands.

Bad input gets one clear line on stderr naming what is wrong (exit code 2),
never a traceback.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from . import __version__

Handler = Callable[[argparse.Namespace], int]


def _add_describe_rig(sub: argparse._SubParsersAction) -> None:
    from .commands import describe_rig

    parser = sub.add_parser(
        'describe-rig',
        help='build the refractive cameras of a rig and report their geometry',
        description=describe_rig.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    describe_rig.add_arguments(parser)
    parser.set_defaults(handler=describe_rig.run)


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    from .commands import simulate

    parser = sub.add_parser(
        'simulate',
        help='render a wavy-water scenario into a recorded bag with ground truth',
        description=simulate.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    simulate.add_arguments(parser)
    parser.set_defaults(handler=simulate.run)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog='wavy-triangulation',
        description='Stochastic triangulation of airborne points seen by a submerged '
        'camera rig through a wavy water surface.',
    )
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    _add_describe_rig(sub)
    _add_simulate(sub)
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
