"""fabshell: discrete shells from as few different elements as possible.

The pipeline (SPEC section 1) is a chain of stages, each a module with one
job: :mod:`~fabshell.cases` / :mod:`~fabshell.inputs` (plans),
:mod:`~fabshell.subdivision`, :mod:`~fabshell.formfind`,
:mod:`~fabshell.planarize`, and the later stages; :mod:`~fabshell.pipeline`
alone knows their order.  ``import fabshell`` is light: the heavy pieces
(OpenCascade, nlopt, matplotlib) load only when used.
"""

__version__ = "0.1.0"
