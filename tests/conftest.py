"""Test-suite settings shared by every test file.

Hypothesis gives each example a 200 ms deadline by default and reports an example that
once took longer as a failure (``DeadlineExceeded``, or ``Flaky`` when a rerun is
faster): a wall-clock assertion that a busy machine breaks. The suite's profile turns
the deadline off; the examples' results are checked, not their time.
"""

from __future__ import annotations

try:
    from hypothesis import settings
except ImportError:  # the tests that use Hypothesis skip or fail on their own import
    pass
else:
    settings.register_profile("twip", deadline=None)
    settings.load_profile("twip")
