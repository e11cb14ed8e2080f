from imitcli.cli import main

main()
