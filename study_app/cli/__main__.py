"""`python -m study_app.cli`: the `study-app` command."""

from study_app.cli import main

raise SystemExit(main())
