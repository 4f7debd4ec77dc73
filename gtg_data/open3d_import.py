"""Open3D, imported without its web visualiser until that is used.

``import open3d`` imports ``open3d.visualization.draw_plotly``, which imports plotly and dash: about 0.4 s of
the 0.9 s the import costs, on every process that needs only Open3D's geometry (the normals' KD-tree order
for points at tied distances, the graphs' radius search). :func:`load_open3d` imports Open3D with that one
module deferred: its three functions (``get_plotly_fig``, ``draw_plotly``, ``draw_plotly_server``) are bound
to forwarders that import the real module on their first call, so a user of the plotly viewer in the same
process gets it as before, at the moment they use it. Where Open3D is already imported, that module is
returned as it is.
"""

from __future__ import annotations

import importlib
import sys
import types

_DEFERRED = "open3d.visualization.draw_plotly"
_FUNCTIONS = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")


def _real_module():
    module = sys.modules.get(_DEFERRED)
    if module is None or getattr(module, "_gtg_deferred", False):
        sys.modules.pop(_DEFERRED, None)
        module = importlib.import_module(_DEFERRED)
    return module


def _forwarder(name: str):
    def forward(*args, **kwargs):
        return getattr(_real_module(), name)(*args, **kwargs)

    forward.__name__ = forward.__qualname__ = name
    forward.__doc__ = f"open3d.visualization.{name} (its module, with plotly and dash, is imported on this first call)"
    return forward


class _DeferredModule(types.ModuleType):
    """Stands in for draw_plotly while Open3D imports: its functions forward, anything else loads the module."""

    _gtg_deferred = True

    def __getattr__(self, name: str):
        if name in _FUNCTIONS:
            return _forwarder(name)
        if name.startswith("__"):  # the import system's probes (__path__, ...): a plain module has none
            raise AttributeError(name)
        return getattr(_real_module(), name)


def load_open3d():
    """The ``open3d`` module (imported here if it is not yet), its plotly/dash viewer deferred to first use."""
    if "open3d" in sys.modules:
        return sys.modules["open3d"]
    stub = _DeferredModule(_DEFERRED)
    sys.modules[_DEFERRED] = stub  # an Open3D that never imports draw_plotly leaves it unused
    try:
        import open3d
    finally:
        if sys.modules.get(_DEFERRED) is stub:
            del sys.modules[_DEFERRED]
    return open3d
