"""``python -m partminer`` runs the command-line interface."""

from partminer.cli import main

if __name__ == "__main__":
    main()
