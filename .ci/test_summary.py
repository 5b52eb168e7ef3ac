#!/usr/bin/env python3
"""Prints one closing line for the JUnit files under a folder: 'tests: N passed, N failed, N skipped'.

catkin_test_results counts each gtest case twice (the file's total and its suites); this counts test cases once.
Exits 1 when any case failed or errored, or when no test ran.
"""
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

root = Path(sys.argv[1] if len(sys.argv) > 1 else "build/test_results")
passed = failed = skipped = 0
for f in sorted(root.rglob("*.xml")):
    try:
        tree = ET.parse(f)
    except ET.ParseError:
        print(f"unreadable test result: {f}")
        failed += 1
        continue
    for case in tree.iter("testcase"):
        if case.find("failure") is not None or case.find("error") is not None:
            failed += 1
        elif case.find("skipped") is not None or case.get("status") == "notrun":
            skipped += 1
        else:
            passed += 1
print(f"tests: {passed} passed, {failed} failed, {skipped} skipped")
sys.exit(1 if failed or passed == 0 else 0)
