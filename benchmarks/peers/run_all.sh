#!/bin/bash
# The peer runs of docs/benchmarks.md, one process per case with a time cap.
# Needs: pip install sospy sumofsquares drake cvxopt   (in a separate environment)
cd "$(dirname "$0")"
run() { local cap=$1; shift; echo "=== $* (cap ${cap}s) $(date +%T)"; timeout "$cap" python "$@" 2>&1 | grep -v "^\s*$"; echo "rc=${PIPESTATUS[0]}"; }
run 600 sospy_snippets.py motzkin cvxopt
run 600 sumofsquares_snippets.py motzkin cvxopt
run 600 drake_snippets.py motzkin clarabel
run 600 drake_snippets.py motzkin scs
run 660 sospy_snippets.py p1 cvxopt
run 660 sospy_snippets.py p1 scs
run 660 sumofsquares_snippets.py p1 cvxopt
run 660 drake_snippets.py p1 clarabel
run 660 drake_snippets.py p1 csdp
run 660 drake_snippets.py p3 clarabel 4
run 660 drake_snippets.py p3 clarabel 16
run 660 sumofsquares_snippets.py p3 cvxopt 4
run 900 sospy_snippets.py p3 scs 4 Mineq
