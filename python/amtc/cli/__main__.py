"""``python -m amtc.cli``: the ``amtc`` command where its console script is not installed."""

from amtc.cli import main

main()
