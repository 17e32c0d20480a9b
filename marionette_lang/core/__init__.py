"""The ground floor: what every other package shares and that imports nothing else of ours.

The IR (`ir`, with `Program`), diagnostics (`diagnostics`), did-you-mean hints (`names`), the take
format (`take`), atomic outputs (`outputs`) and exit codes (`exits`). docs/architecture.md shows
the floors above it.
"""
