"""Test support shared by the tests and the benchmark scripts: the wire fuzzer (:mod:`support.fuzz`) and the fault campaign (:mod:`support.campaign`).

Imported as ``support`` with tests/ on ``sys.path`` (pytest puts it there for tests/conftest.py; the benchmarks insert it).
"""
