"""companion.law is kept one release as a deprecated re-export of quadlaws.law (docs/laws.md)."""

import importlib
import sys
import warnings


def test_companion_law_re_exports_the_contract_with_a_deprecation_warning():
    sys.modules.pop("companion.law", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("companion.law")
    import quadlaws.law as new

    assert old.Law is new.Law and old.LawContext is new.LawContext and old.step_signature is new.step_signature
    messages = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    assert messages == ["companion.law is deprecated: import quadlaws.law instead"]
