"""The public API is pinned: every public module's ``__all__`` against ``tests/public_api.json``.

Every public module of ``stability`` and ``simulate`` (no component of its dotted name starts
with ``_``) must define ``__all__``, and its names, sorted, must equal the committed record.
On a deliberate change of the public API, regenerate the record and commit it with the
change::

    python tests/public_api.py --write

(``python tests/public_api.py`` alone prints the differences.)
"""

import public_api


def test_every_public_module_has_all():
    _, missing = public_api.current_api()
    assert not missing, f"public modules without __all__ (define one): {', '.join(missing)}"


def test_all_matches_the_committed_record():
    actual, _ = public_api.current_api()
    assert public_api.API_FILE.exists(), f"{public_api.API_FILE} is missing: {public_api.REGENERATE}"
    text = public_api.diff_api(public_api.load_api(), actual)
    assert not text, (f"the public API differs from {public_api.API_FILE.name}:\n{text}\n\n"
                      f"if the change is deliberate, regenerate with: {public_api.REGENERATE}")


def test_all_names_exist():
    # every name __all__ promises can be imported from its module
    actual, _ = public_api.current_api()
    import importlib

    absent = [f"{mod}.{name}" for mod, names in actual.items() for name in names
              if not hasattr(importlib.import_module(mod), name)]
    assert not absent, f"names in __all__ that the module does not define: {', '.join(absent)}"


def test_diff_names_the_changes():
    old = {"pkg": ["a", "b"], "pkg.gone": ["x"]}
    new = {"pkg": ["a", "c"], "pkg.new": ["y"]}
    text = public_api.diff_api(old, new)
    assert "pkg: added c" in text and "pkg: removed b" in text
    assert "module pkg.gone is gone" in text and "new public module pkg.new: y" in text
    assert public_api.diff_api(new, new) == ""
