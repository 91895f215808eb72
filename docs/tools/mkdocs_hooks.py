"""MkDocs hooks of the docs site (``hooks:`` in mkdocs.yml).

Docstrings show Python lists and tuples such as ``['rule', 'aecms']`` in prose and in doctest output;
Markdown reads ``[...]`` as a reference link, and mkdocs-autorefs then warns that it finds no target
``'rule', 'aecms'``, which fails ``mkdocs build --strict``. A target that is not a dotted Python
identifier can never name an API object, so those warnings are dropped; an unresolved reference to
an identifier (a renamed class, a typo) still fails the build.
"""

from __future__ import annotations

import logging
import re

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")
_UNRESOLVED = re.compile(r"Could not find cross-reference target '(.*)'$")
_AUTOREFS_LOGGERS = ("mkdocs.plugins.mkdocs_autorefs._internal.plugin", "mkdocs.plugins.mkdocs_autorefs",
                     "mkdocs.plugins.mkdocs_autorefs.plugin")


class _LiteralBrackets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        m = _UNRESOLVED.search(record.getMessage())
        return not (m and not _IDENTIFIER.match(m.group(1)))


_FILTER = _LiteralBrackets()


def on_startup(**kwargs: object) -> None:
    for name in _AUTOREFS_LOGGERS:
        logging.getLogger(name).addFilter(_FILTER)
