"""Shared test set-up.

``tests`` is a package (every folder has an ``__init__.py``), so a test module
imports the shared helpers as ``tests.helpers.*`` and no two test files clash by
name. The helper modules get pytest's assertion rewriting, so that their asserts
report the values as a test's own do.
"""

import pytest

pytest.register_assert_rewrite("tests.helpers")
