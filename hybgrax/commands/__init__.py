"""CLI subcommand groups; each module has ``register(subparsers)`` (see ``hybgrax.cli``)."""
