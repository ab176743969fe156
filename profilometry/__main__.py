"""``python -m profilometry``: the same as the ``profilometry`` command."""

from profilometry.app.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
