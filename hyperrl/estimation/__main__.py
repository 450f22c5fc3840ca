"""``python -m hyperrl.estimation fit|accuracy|robustness`` (:mod:`hyperrl.estimation.command`)."""

from hyperrl.estimation.command import main

raise SystemExit(main())
