"""``python -m hyperdrive`` runs the command line."""

from hyperdrive.cli import main

main()
