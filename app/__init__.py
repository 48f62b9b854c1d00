"""The application layer: the ``armreflex`` CLI, evaluation, the bench and the demo.

The only package that imports both :mod:`armreflex.sw` and
:mod:`armreflex.training`; it imports training only inside the commands
that need it.
"""
