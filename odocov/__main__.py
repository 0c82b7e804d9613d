"""``python -m odocov``."""

from odocov.cli.main import main

main()
