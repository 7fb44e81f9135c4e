"""``python -m lcfact``."""

from lcfact.cli import main

main()
