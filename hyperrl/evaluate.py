"""``python -m hyperrl.evaluate RUN... --out DIR``: generalization maps (:mod:`hyperrl.evaluation.command`)."""

from hyperrl.evaluation.command import main

if __name__ == "__main__":
    raise SystemExit(main())
