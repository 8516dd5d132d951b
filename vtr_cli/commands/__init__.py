"""The subcommands: one module each, a plain function taking a config dataclass and returning a
result dataclass; ``vtr_cli.cli`` parses, calls them and prints. Nothing below imports them."""
