"""Command implementations behind `wmm` (one module per subcommand: add_arguments(parser), main(args) -> int)."""
