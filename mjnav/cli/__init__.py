"""Stage 5, cli: thin ``mjnav`` commands; each parses, calls one library function and prints."""

from mjnav.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
