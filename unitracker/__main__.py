"""``python -m unitracker JOB ...``: the ``unitracker`` command (:mod:`unitracker.cli`)."""

from unitracker.cli import main

main()
