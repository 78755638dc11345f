"""`ude-offboard` command line: demo, fly, identify, replay, report, export, import, analyze, tune,
experiment.

The handlers live beside this module, one file per family; this one maps the library's
errors to exit codes (cli/exit_codes.py, docs/design.md §7).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from ude_offboard.cli.analysis_commands import analyze_main, experiment_main, tune_main
from ude_offboard.cli.campaign_commands import campaign_main
from ude_offboard.cli.exit_codes import EXIT_FAILED, EXIT_LINK, EXIT_OK, EXIT_USAGE
from ude_offboard.cli.flight_commands import demo_main, fly_main
from ude_offboard.cli.identify_command import identify_main
from ude_offboard.cli.log_commands import export_main, import_main, replay_main, report_main
from ude_offboard.cli.parser import build_parser
from ude_offboard.errors import ConfigError, LinkError, LogError

__all__ = ["EXIT_FAILED", "EXIT_LINK", "EXIT_OK", "EXIT_USAGE", "main"]

HANDLERS: dict[str, Callable] = {
    "demo": demo_main,
    "fly": fly_main,
    "identify": identify_main,
    "replay": replay_main,
    "report": report_main,
    "export": export_main,
    "import": import_main,
    "analyze": analyze_main,
    "tune": tune_main,
    "experiment": experiment_main,
    "campaign": campaign_main,
}

_parser = build_parser  # the parser, for tests and documentation tools


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return HANDLERS[args.command](args)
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
