"""Shell completion of the ``phev-marl`` dispatcher (bash, zsh through bashcompinit).

``eval "$(phev-marl -sc install=bash)"`` (or ``phev-marl train -sc install=bash``, Hydra's spelling)
registers one completion for ``phev-marl``: the command names after ``phev-marl``, Hydra's own
completion after ``phev-marl train`` (config groups, their options and every key, asked from
``phev-marl train -sc query=bash``, which the dispatcher hands to Hydra), and the ``key=`` names of
the other commands. Hydra's own install script cannot serve here: it registers the completion for
the program name it is given, ``phev-marl train``, and asks ``phev-marl -sc query=bash``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

__all__ = ["SHELLS", "completion_script", "completion_request"]

SHELLS: tuple[str, ...] = ("bash", "zsh")
"""The shells :func:`completion_script` writes for."""

_FLAGS = ("-sc", "--shell-completion")

_BASH = r"""_phev_marl_completion()
{
    local word="${COMP_WORDS[COMP_CWORD]}" choices
    if (( COMP_CWORD <= 1 )); then
        choices="@COMMANDS@"
    else
        case "${COMP_WORDS[1]}" in
            train)
                # Hydra completes "<app> <args>": the app is "train" once "phev-marl" is cut off.
                choices=$(COMP_POINT=$COMP_POINT COMP_LINE="${COMP_LINE#*phev-marl}" phev-marl train -sc query=bash 2>/dev/null)
                ;;
@CASES@
        esac
    fi
    COMPREPLY=($(compgen -o nospace -o default -W "$choices" -- "$word"))
}
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _phev_marl_completion phev-marl
"""

_UNINSTALL = "complete -r phev-marl 2> /dev/null\nunset -f _phev_marl_completion\n"


def completion_request(argv: list[str]) -> tuple[str, str] | None:
    """``(action, shell)`` of a ``-sc install=bash`` / ``uninstall=zsh`` / ``query=bash`` argument
    pair anywhere in ``argv``; None without one.

    Raises:
        ValueError: for a malformed request or a shell this script does not write.
    """
    for i, arg in enumerate(argv):
        if arg in _FLAGS:
            value = argv[i + 1] if i + 1 < len(argv) else ""
            action, _, shell = value.partition("=")
            if action not in ("install", "uninstall", "query") or not shell:
                raise ValueError(f"{arg} expects install=SHELL, uninstall=SHELL or query=SHELL, got {value!r}; "
                                 f'e.g. eval "$(phev-marl -sc install=bash)"')
            if shell not in SHELLS:
                raise ValueError(f"shell completion is written for {' and '.join(SHELLS)}, not {shell!r}.")
            return action, shell
    return None


def completion_script(action: str, shell: str, commands: Iterable[str], command_keys: Mapping[str, Iterable[str]]
                      ) -> str:
    """The script that ``eval`` runs to install (or remove) the completion of ``phev-marl``.

    Args:
        action: ``install`` or ``uninstall``.
        shell: one of :data:`SHELLS`.
        commands: the sub-commands (completed after ``phev-marl``).
        command_keys: each sub-command's ``key=value`` keys but ``train`` (whose completion is Hydra's).
    """
    if action == "uninstall":
        return _UNINSTALL
    cases = "\n".join(f"            {name}) choices=\"{' '.join(f'{k}=' for k in sorted(keys))}\" ;;"
                      for name, keys in command_keys.items() if name != "train")
    script = (_BASH.replace("@COMMANDS@", " ".join([*commands, "--help", "--version"]))
              .replace("@CASES@", cases))
    if shell == "zsh":
        script = "autoload -Uz bashcompinit && bashcompinit\n" + script
    return script
