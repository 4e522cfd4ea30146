"""Deprecated home of the law contract, kept as a re-export for one release: plug-ins import ``quadlaws.law``.

The control laws moved out of the daemon's package into ``quadlaws`` (docs/laws.md, "Where a law imports from"); a
plug-in written against ``companion.law`` keeps working, with a DeprecationWarning naming the new module."""

import warnings

from quadlaws.law import *  # noqa: F403

warnings.warn("companion.law is deprecated: import quadlaws.law instead", DeprecationWarning, stacklevel=2)
