"""``python -m cli ...`` is the `companion` command (tests run it in a subprocess this way)."""

from cli.main import main

raise SystemExit(main())
