"""`python -m imitcli`."""

from imitcli.cli import main

if __name__ == "__main__":
    main()
