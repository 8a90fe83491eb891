"""One module per `vchain` verb, each with `add_arguments(parser)` and `main(args) -> int`. A verb imports engines
and tools.cli.args, never another verb."""
