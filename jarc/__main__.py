"""`python -m jarc`: the `jarc` command line."""

from .cli import main


raise SystemExit(main())
