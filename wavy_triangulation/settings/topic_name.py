"""A topic name checked by rcl's rules, without ROS.

:func:`topic_name_problem` refuses what rclpy's ``validate_topic_name`` (rcl's
``rcl_validate_topic_name``) refuses, with rcl's wording, and then what every node would
refuse once the name is expanded (``rcl_expand_topic_name`` + ``rmw_validate_full_topic_name``)
whatever its name and namespace: a repeated ``/``, a substitution other than ``{node}``,
``{ns}`` and ``{namespace}``, a name longer than a full topic name may be.
"""
from __future__ import annotations

SUBSTITUTIONS = ('node', 'ns', 'namespace')
MAX_LENGTH = 255 - 8  # rmw: a full topic name of at most RMW_TOPIC_MAX_NAME_LENGTH characters


def _alnum(c: str) -> bool:
    return c.isascii() and c.isalnum()


def _digit(c: str) -> bool:
    return '0' <= c <= '9'


def rcl_topic_name_problem(name: str) -> str | None:
    """Why rcl refuses ``name`` as a topic name (rcl's message), or None when it is valid."""
    if not name:
        return 'topic name must not be empty string'
    if _digit(name[0]):
        return 'topic name token must not start with a number'
    if name[-1] == '/':
        return 'topic name must not end with a forward slash'
    brace = None  # index of the open '{'
    for i, c in enumerate(name):
        if _alnum(c):
            if _digit(c) and brace is not None and i - 1 == brace:
                return 'substitution name must not start with a number'
        elif c == '_':
            pass
        elif c == '/':
            if brace is not None:
                return "substitution name must not contain characters other than alphanumerics or '_'"
        elif c == '~':
            if i != 0:
                return "topic name must not have tilde '~' unless it is the first character"
        elif c == '{':
            if brace is not None:
                return "substitution name must not contain characters other than alphanumerics or '_'"
            brace = i
        elif c == '}':
            if brace is None:
                return "topic name must not have unmatched (unbalanced) curly braces '{}'"
            brace = None
        elif brace is not None:
            return "substitution name must not contain characters other than alphanumerics or '_'"
        else:
            return "topic name must not contain characters other than alphanumerics, '_', '~', '{', or '}'"
    if brace is not None:
        return "topic name must not have unmatched (unbalanced) curly braces '{}'"
    # rcl checks the character after a leading '~' in this loop, which stops before the last
    # character: so '~a' passes and '~ab' does not (as rcl)
    for i in range(len(name) - 1):
        if name[i] == '/':
            if _digit(name[i + 1]):
                return 'topic name token must not start with a number'
        elif i == 1 and name[0] == '~':
            return "topic name must not have a tilde '~' that is not followed by a forward slash '/'"
    return None


def topic_name_problem(name: str) -> str | None:
    """Why no node could use ``name`` as a topic name (one line), or None (module docstring)."""
    problem = rcl_topic_name_problem(name)
    if problem is not None:
        return problem
    if '//' in name:
        return "topic name must not contain repeated '/'"
    start = name.find('{')
    while start >= 0:
        end = name.index('}', start)
        if name[start + 1:end] not in SUBSTITUTIONS:
            return (f'unknown substitution {name[start:end + 1]} (known: '
                    + ', '.join('{' + s + '}' for s in SUBSTITUTIONS) + ')')
        start = name.find('{', end)
    if len(name) > MAX_LENGTH:
        return f'topic name must not be longer than {MAX_LENGTH} characters'
    return None
