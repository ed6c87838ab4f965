"""``python -m covcon.server.cli``: the same as the ``covcon`` command."""

from . import main

if __name__ == "__main__":
    raise SystemExit(main())
