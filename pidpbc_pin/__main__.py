"""``python -m pidpbc_pin``: the ``pidpbc`` command (:func:`pidpbc_pin.cli.main`)."""

from __future__ import annotations

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
