"""Run the `fmpy` command line (fmpy.cli.main, the same code as the `fmpy` command) and leave
without the interpreter teardown.

pythonfmu 0.7.0 can abort at interpreter exit ("corrupted double-linked list", status 134) after
an FMU instance was freed, although the simulation and its result file are complete
(docs/reliability.md). Scripts that need a reliable exit status call this instead of `fmpy`:

    python examples/fmpy_cli.py simulate dist/GearTransmission.fmu --input-file ... --output-file ...
"""
import os
import sys


def exit_without_teardown(rc: int) -> None:
    """Flush the output and end the process with status rc, skipping the interpreter teardown."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    from fmpy.cli import main

    sys.argv[0] = "fmpy"
    rc = 0
    try:
        main()
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    exit_without_teardown(rc)
