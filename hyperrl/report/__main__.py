"""``python -m hyperrl.report``: the report's command line (:func:`hyperrl.report.command.main`)."""

from __future__ import annotations

from hyperrl.report.command import main

raise SystemExit(main())
