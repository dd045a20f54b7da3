#!/usr/bin/env python3
"""Inclusive instructions per evaluation of each function, from two callgrind runs of the
same program with N and 0 evaluations: (count(N) - count(0)) / N.

usage: per_eval_profile.py CALLGRIND_N CALLGRIND_0 N [PATTERN...]
"""
import re
import subprocess
import sys


def inclusive(path):
    out = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", "--threshold=100", path],
        capture_output=True, text=True, check=True).stdout
    costs = {}
    line_re = re.compile(r"^\s*([\d,]+) \([^)]*\)\s+(\S.*?):(.+) \[(.+)\]\s*$")
    for line in out.splitlines():
        m = line_re.match(line)
        if m:  # function-level entries carry their object file in brackets
            name = m.group(3)
            costs[name] = costs.get(name, 0) + int(m.group(1).replace(",", ""))
    return costs


def main():
    a, b, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    pats = sys.argv[4:]
    ca, cb = inclusive(a), inclusive(b)
    rows = []
    for name, v in ca.items():
        d = (v - cb.get(name, 0)) / n
        if d >= 50 and (not pats or any(p in name for p in pats)):
            rows.append((d, name))
    for d, name in sorted(rows, reverse=True):
        short = re.sub(r"<[^<>]*>", "<>", name)
        for _ in range(5):
            short = re.sub(r"<[^<>]*>", "<>", short)
        print(f"{d:10.0f}  {short[:150]}")


main()
