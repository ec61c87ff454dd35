#!/usr/bin/env python3
"""bullet_therapy from a checkout: the same program as the `bullet-therapy` command."""
import sys

from bullet_therapy.commands.cli import main

if __name__ == "__main__":
    sys.exit(main())
