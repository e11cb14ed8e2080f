"""The bodies of the Hydra-composed commands (train, sweep, evaluate, adapt) and their Hydra apps."""
