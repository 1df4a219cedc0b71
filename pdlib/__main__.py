"""``python -m pdlib`` is the same as the ``pdlib`` console script."""

from pdlib.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
