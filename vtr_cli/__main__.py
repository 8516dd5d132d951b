"""Entry point for ``python -m vtr_cli``."""

from vtr_cli.cli import main

if __name__ == "__main__":
    main()
