"""The `jaxwalk` command line.

    jaxwalk simulate CONFIG [--set section.key=value ...] [--json] [--out FILE.npz]
    jaxwalk cellmap CONFIG [--set section.key=value ...] [--json] [--out DIR] [--first]
                   [--format npz|netcdf]
                   [--resume DIR] [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxwalk plot KIND INPUT [--out FILE] [--set section.key=value ...]
    jaxwalk report INPUT [--set section.key=value ...] [--json]
    jaxwalk robustness CONFIG [--set section.key=value ...] [--json] [--resolution M]
                       [--block stone|plateau]
    jaxwalk refine INPUT [--set section.key=value ...] [--json] [--iterations N]
    jaxwalk continue CONFIG --param NAME --to VALUE [--method arclength|study] [--json]
    jaxwalk optimize CONFIG [--method nelder-mead|gradient|both] [--json] [--out DIR]
    jaxwalk sweep CONFIG [--set section.key=value ...] [--json] [--out DIR] [--resume DIR]
                 [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxwalk keys WALKER

Results go to stdout (a table, or one JSON object with `--json`); logs and progress
go to stderr. Bad input exits with status 2 and one line saying what was wrong.
"""

from ._main import main
from ._text import print_branch

__all__ = ["main", "print_branch"]
