"""``python -m covcon``: the same as the ``covcon`` command."""

from covcon.server.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
