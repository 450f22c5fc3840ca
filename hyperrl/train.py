"""``python -m hyperrl.train [key=value ...]``: train from any folder (:mod:`hyperrl.training.command`)."""

from hyperrl.training.command import main

if __name__ == "__main__":
    main()
