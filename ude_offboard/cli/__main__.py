"""`python -m ude_offboard.cli`: the same as the `ude-offboard` command."""

from ude_offboard.cli import main

raise SystemExit(main())
