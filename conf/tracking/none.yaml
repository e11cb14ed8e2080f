# No tracking besides the run directory (the default).
kind: none
uri: null
experiment: imitcli
