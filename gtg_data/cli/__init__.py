"""The `gtg-data` command line. Each verb lives in its own module here and exposes `register(subparsers)`.

A verb module defines `register(subparsers)`, which adds one sub-parser and sets `func=<callable(args) -> int>`
on it. `main` discovers every module of this package (except `main` and names starting with `_`), so a new
verb is one new file and nothing else.
"""
