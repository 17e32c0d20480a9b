"""The subcommands of `marionette`, one module each, all of one shape (docs/cli.md):

- `NAME: str`, the word typed after `marionette`;
- `HELP: str`, its line in `marionette --help`;
- `arguments(parser)`, which declares its arguments on the sub-parser `cli.py` made for it;
- `run(args) -> int`, which does the work and returns an exit status (`core.exits.Exit`).

A module is named after its command, with a trailing `_` where the name is a Python keyword or
builtin (`import_`, `compile_`). `cli.py` lists them by name and imports only the one asked for,
so each keeps its top-level imports to what its arguments need (help texts and defaults); the
libraries it drives are imported by `run`. Argument types and options shared by several commands
live in `options`.
"""
