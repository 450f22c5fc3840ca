"""``python -m hyperrl.control RUN... --episodes N --out DIR`` (:mod:`hyperrl.control.command`)."""

from hyperrl.control.command import main

raise SystemExit(main())
