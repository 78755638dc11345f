"""`ude-offboard` command line: demo, fly, identify, replay, report, export, import, analyze, tune,
experiment.

The handlers live beside this module, one file per family; this one maps the library's
errors to exit codes (cli/exit_codes.py, docs/design.md §7).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_LINK, EXIT_OK, EXIT_USAGE
from ude_offboard.cli.parser import build_parser
from ude_offboard.errors import ConfigError, LinkError, LogError

__all__ = ["EXIT_FAILED", "EXIT_LINK", "EXIT_OK", "EXIT_USAGE", "main"]

# command -> (module beside this one, its handler). A handler's module is imported when its
# command runs: the analysis commands pull in scipy, the experiments and campaigns the
# simulated vehicle, none of which `report` or `--help` needs (docs/design.md §7.2).
HANDLERS: dict[str, tuple[str, str]] = {
    "demo": ("flight_commands", "demo_main"),
    "fly": ("flight_commands", "fly_main"),
    "identify": ("identify_command", "identify_main"),
    "replay": ("log_commands", "replay_main"),
    "report": ("log_commands", "report_main"),
    "export": ("log_commands", "export_main"),
    "import": ("log_commands", "import_main"),
    "analyze": ("analysis_commands", "analyze_main"),
    "tune": ("analysis_commands", "tune_main"),
    "experiment": ("analysis_commands", "experiment_main"),
    "campaign": ("campaign_commands", "campaign_main"),
}


def handler(command: str) -> Callable[[argparse.Namespace], int]:
    """The function that runs `command`, its module imported now."""
    module, name = HANDLERS[command]
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def _parser() -> argparse.ArgumentParser:
    """The parser with every command's arguments added, for tests and documentation tools."""
    return build_parser(complete=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return handler(args.command)(args)
    except ConfigError as e:
        print(f"ude-offboard: config error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except LinkError as e:
        print(f"ude-offboard: link error: {e}", file=sys.stderr)
        return EXIT_LINK
    except LogError as e:
        print(f"ude-offboard: log error: {e}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as e:  # a path the user gave (an output directory, a file) is unusable
        print(f"ude-offboard: {e.strerror or e}: {e.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return EXIT_FAILED
