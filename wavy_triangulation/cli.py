"""The ``wavy-triangulation`` command line: one command, several subcommands.

Bad input (any :class:`~wavy_triangulation.errors.WavyError`) gets one clear line on stderr
naming what is wrong (exit code 2), never a traceback; anything else is a bug and gives one. Ctrl-C exits 130 and SIGTERM 143 with one line, at any moment (also
while the modules are still being imported); a closed output pipe (``... | head -1``)
ends the command quietly (exit 141, as a process killed by SIGPIPE).
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Callable, Sequence

from . import __version__
from .errors import WavyError
from .stop import Terminated, caused_by_interrupt, exit_code, import_or_stop, raise_on_sigterm, signal_name

Handler = Callable[[argparse.Namespace], int]


# name -> (module under wavy_triangulation.commands, one-line help); each module
# provides add_arguments(parser), run(args) and a docstring shown by --help
COMMANDS = {
    'describe-rig': ('describe_rig', 'build the refractive cameras of a rig and report their geometry'),
    'simulate': ('simulate', 'render a wavy-water scenario into a recorded bag with ground truth'),
    'replay': ('replay', 'process a recorded bag offline into an output bag of estimates'),
    'replay-batch': ('replay_batch', 'replay many bags (and long bags in chunks) in parallel on Ray, resumable'),
    'report': ('report', 'summary table and plots of an output bag, with errors against ground truth'),
    'learn-distortion': ('learn_distortion', 'learn each camera\'s Sigma_x from a bag of a static scene'),
    'run': ('run', 'start the live triangulation node with a parameter file'),
    'play': ('play', 'publish a recorded bag to its topics in real time'),
    'calibrate': ('calibrate', 'calibrate the cameras\' flat ports and the rig from checkerboard views'),
}


def _add_command(sub: argparse._SubParsersAction, name: str, module_name: str, help_text: str, *,
                 full: bool) -> None:
    if not full:  # listed (name and help), its module not imported: it is not the command given
        sub.add_parser(name, help=help_text)
        return
    module = importlib.import_module(f'.commands.{module_name}', __package__)
    parser = sub.add_parser(name, help=help_text, description=module.__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    parser.set_defaults(handler=module.run)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered; ``only``: the one command whose module is
    imported and whose arguments are added (the others are listed by name and help: a command's imports
    take up to a second, and a command needs only its own); ``''``: none; None: all."""
    parser = argparse.ArgumentParser(
        prog='wavy-triangulation',
        description='Stochastic triangulation of airborne points seen by a submerged '
        'camera rig through a wavy water surface.',
    )
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in COMMANDS.items():
        _add_command(sub, name, module_name, help_text, full=only is None or name == only)
    return parser


# commands that run a ROS node: rclpy handles SIGINT/SIGTERM itself
_ROS_COMMANDS = {'run', 'play'}
SIGPIPE_EXIT = 141


def _command_named(argv: Sequence[str]) -> str | None:
    return next((a for a in argv if a in COMMANDS), None)


def _stderr(line: str) -> None:
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass  # stderr itself is gone: nothing to tell


def _quiet_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's last flush is silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _run(argv: Sequence[str] | None, command: str | None) -> int:
    # the command's imports take up to a second; a signal then stops right after them (stop.import_or_stop)
    modules = [f'{__package__}.commands.{COMMANDS[command][0]}'] if command else []
    stopped = import_or_stop(f'wavy-triangulation{" " + command if command else ""}', modules)
    if stopped is not None:
        return stopped
    parser = build_parser(only=command or '')  # no command: none imported
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, 'handler', None)
    if handler is None:
        parser.print_help()
        return 2
    try:
        code = handler(args)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except BrokenPipeError:
        raise
    except WavyError as exc:
        _stderr(f'wavy-triangulation {args.command}: error: {exc}')
        return 2
    except OSError as exc:
        # a file-system failure in a library's own open (rosbags, OpenCV, matplotlib): the files this
        # package opens are converted to InputError / OutputError naming the path where they are opened
        _stderr(f'wavy-triangulation {args.command}: error: {exc}')
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wavy-triangulation`` console script."""
    words = list(sys.argv[1:] if argv is None else argv)
    command = _command_named(words)
    if command not in _ROS_COMMANDS:
        raise_on_sigterm()
    try:
        return _run(argv, command)
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
        _stderr(f'wavy-triangulation{" " + command if command else ""}: stopped by {signal_name(signum)}')
        return exit_code(signum)
    except ImportError as exc:  # a Ctrl-C inside a C extension's initialisation (a command's lazy rclpy import)
        if not caused_by_interrupt(exc):
            raise
        _stderr(f'wavy-triangulation{" " + command if command else ""}: stopped by SIGINT')
        return exit_code(signal.SIGINT)
    except BrokenPipeError:
        _quiet_stdout()
        return SIGPIPE_EXIT


if __name__ == '__main__':
    sys.exit(main())
