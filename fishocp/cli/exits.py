"""The command line's exit codes, one per kind of answer (the README's table of them).

0: feasible, or the command done; 1: infeasible; 2: bad input (one line naming the file, the
key and what is allowed, before any work); 3: undecided (a solver that failed, a budget spent,
an export that is not certified); 4: the work was done and writing its result failed;
130: interrupted by SIGINT (SIGTERM is 143, :data:`fishocp.runtime.interrupt.EXIT_CODES`).
"""
EXIT_OK, EXIT_INFEASIBLE, EXIT_BAD_INPUT, EXIT_UNDECIDED = 0, 1, 2, 3
EXIT_WRITE_FAILED = 4          # the work was done, writing its result failed (disk full, ...)
EXIT_INTERRUPTED = 130         # SIGINT; SIGTERM is 143 (fishocp.runtime.interrupt.EXIT_CODES)
