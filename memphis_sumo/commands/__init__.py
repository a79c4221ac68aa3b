"""One module per `memphis-sumo` subcommand; each has `register(subparsers)` setting `func`."""
