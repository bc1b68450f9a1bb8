"""`python -m meshreducer` runs the command line."""

from .cli import main

main()
