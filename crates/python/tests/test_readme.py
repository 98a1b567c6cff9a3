"""The README's "From Python" example runs as a doctest."""

import doctest


def test_the_readmes_python_example_runs(repo):
    result = doctest.testfile(str(repo / "README.md"), module_relative=False, verbose=False)
    assert result.attempted >= 8, "the README's Python example is missing"
    assert result.failed == 0
