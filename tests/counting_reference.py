"""A served reference for the ReferencePool test: each round sums a range and reports its length."""

import sys

from experiments.bench.parallel import serve

if __name__ == "__main__":
    n = int(sys.argv[3])      # --serve-reference NAME N INDEX
    serve(lambda: len([sum(range(n))]) * n)
