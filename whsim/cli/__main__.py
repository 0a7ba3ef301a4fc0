"""``python -m whsim.cli``: the ``whsim`` console script."""

from whsim.cli.main import main

main()
