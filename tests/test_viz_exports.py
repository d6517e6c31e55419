"""``pidpbc_pin.viz`` names exactly the public names of its two modules, lazily.

Type checkers see them through star imports of ``plots`` and ``meshcat`` (their
``__all__``); at run time ``__getattr__`` imports the module a name lives in. The two must
name the same set, and each name must be the module's own object.
"""

from __future__ import annotations

from pidpbc_pin import viz
from pidpbc_pin.viz import meshcat, plots


def test_the_lazy_table_is_the_union_of_the_modules_all():
    assert viz.__all__ == sorted(viz.__all__)
    assert set(viz.__all__) == set(plots.__all__) | set(meshcat.__all__)
    assert dir(viz) == viz.__all__


def test_each_name_is_the_modules_object():
    for module in (plots, meshcat):
        for name in module.__all__:
            assert getattr(viz, name) is getattr(module, name), name
