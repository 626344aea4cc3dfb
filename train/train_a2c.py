"""Thin script: A2C through Brax's PPO machinery (same as `mjnav train --algo a2c`)."""

import sys

from mjnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", "--algo", "a2c", *sys.argv[1:]]))
