"""fabshell: discrete shells from as few different elements as possible.

The pipeline (SPEC section 1) is a chain of stages, each a module with one
job: :mod:`~fabshell.io.cases` / :mod:`~fabshell.io.inputs` (plans),
:mod:`~fabshell.shape.subdivision`, :mod:`~fabshell.shape.formfind`,
:mod:`~fabshell.shape.planarize`, and the later stages; :mod:`~fabshell.pipeline`
alone knows their order.  ``import fabshell`` is light: the heavy pieces
(OpenCascade, nlopt, matplotlib) load only when used.
"""

__version__ = "0.1.0"

__all__ = ["run", "write_package", "RunResult", "RunParameters", "InputError", "FormError"]

_LAZY = {
    "run": ("api", "run"),
    "write_package": ("io.package", "write_package"),
    "RunResult": ("pipeline", "RunResult"),
    "RunParameters": ("params", "RunParameters"),
    "InputError": ("errors", "InputError"),
    "FormError": ("errors", "FormError"),
}


def __getattr__(name: str):
    """The public API, imported on first use (``import fabshell`` stays light)."""
    if name in _LAZY:
        from importlib import import_module

        module, attr = _LAZY[name]
        return getattr(import_module(f".{module}", __name__), attr)
    raise AttributeError(f"module 'fabshell' has no attribute {name!r}")
