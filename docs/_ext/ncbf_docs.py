"""The Sphinx extension of the ncbf-gym documentation.

* Pages generated from the code when the build starts (into ``docs/_generated/``, not
  tracked): one page per registered environment id, the safety record's keys, the filter
  presets, and one API page per public module (``automodule``).
* ``ncbf-run``: a directive that executes its Python code when the docs build (one
  namespace and one scratch folder per page) and shows the code and what it printed; a
  snippet that raises fails the build. ``-D ncbf_run_snippets=0`` shows the code without
  running it (for a quick look at the pages).
* ``ncbf_reference = False`` (a project that only wants the directive) turns off the
  generated pages and the checks below.
* Checks that fail a ``-W`` build: every public name (each public module's ``__all__``,
  and the package's own ``__all__``, by the module that defines the name) is in the
  API reference and has a docstring.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import inspect
import io
import json
import os
import pkgutil
import tempfile
import traceback
from pathlib import Path
from typing import Any, ClassVar

from docutils import nodes
from docutils.parsers.rst import directives
from sphinx.application import Sphinx
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

GENERATED = "_generated"
"""Folder of the generated pages, inside the docs' source folder."""

PARTS = {
    "the package": ("ncbf_gym",),  # the package itself only
    "core math (numba kernels; no Gymnasium)": ("ncbf_gym.core",),
    "the filter": ("ncbf_gym.filter", "ncbf_gym.barriers", "ncbf_gym.safe_rl"),
    "environments": ("ncbf_gym.envs", "ncbf_gym.lead", "ncbf_gym.registration"),
    "wrappers and adapters": ("ncbf_gym.wrappers", "ncbf_gym.sb3"),
    "agents": ("ncbf_gym.agents",),
    "experiments and the command line": ("ncbf_gym.experiments", "ncbf_gym.cli"),
    "foundations": (
        "ncbf_gym.params",
        "ncbf_gym.errors",
        "ncbf_gym.actions",
        "ncbf_gym.dynamics",
    ),
}
"""The API reference's sections and the module prefixes each holds."""


def public_modules() -> list[str]:
    """Every public module of ``ncbf_gym`` (no part of its name starts with ``_``),
    including ``ncbf_gym.agents`` (installed from the repository's ``agents/``)."""
    import ncbf_gym
    import ncbf_gym.agents

    names = ["ncbf_gym"]
    for package in (ncbf_gym, ncbf_gym.agents):
        if package is ncbf_gym.agents:
            names.append("ncbf_gym.agents")
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                names.append(info.name)
    return sorted(set(names))


def public_names() -> dict[str, str]:
    """``{module.name: the module that defines it}`` for every name of every public
    module's ``__all__`` (a name re-exported by a package is defined elsewhere)."""
    modules = public_modules()
    defined = {name: _defined_in(name) for name in modules}
    out: dict[str, str] = {}
    for name in modules:
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", ()):
            out[f"{name}.{attr}"] = _home(name, attr, module, defined)
    return out


def _defined_in(module_name: str) -> set[str]:
    """The top-level names a module's source assigns or defines (not those it imports)."""
    source = ModuleAnalyzer.for_module(module_name).code
    names: set[str] = set()
    for node in ast.parse(source).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        for target in targets:
            for leaf in ast.walk(target):
                if isinstance(leaf, ast.Name):
                    names.add(leaf.id)
    return names


def _home(name: str, attr: str, module: Any, defined: dict[str, set[str]]) -> str:
    obj = getattr(module, attr)
    if _is_definition(obj) and getattr(obj, "__module__", "").startswith("ncbf_gym"):
        return obj.__module__
    if attr in defined[name] or attr == "__version__":
        return name
    for other, names in defined.items():  # data re-exported from another module
        if attr in names and getattr(importlib.import_module(other), attr, None) is obj:
            return other
    return name


def _is_definition(obj: Any) -> bool:
    """A class or a function (numba's compiled functions and cached ones included: they
    wrap a Python function, ``__wrapped__``), rather than data."""
    return inspect.isclass(obj) or inspect.isroutine(inspect.unwrap(obj))


def _write(path: Path, text: str) -> None:
    """Write ``text`` unless the file already holds it (keeps Sphinx's rebuilds small)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


# ---------------------------------------------------------------------- API pages
def _api_pages(out: Path) -> None:
    sections: dict[str, list[str]] = {title: [] for title in PARTS}
    homes = public_names()
    for name in public_modules():
        parts = [(t, p) for t, prefixes in PARTS.items() if t != "the package" for p in prefixes]
        title = next((t for t, p in parts if _under(name, p)), "foundations")
        if name == "ncbf_gym":
            title = "the package"
        sections[title].append(name)
        _write(out / "api" / f"{name}.rst", _module_page(name, homes))
    lines = [
        "# API reference",
        "",
        "Every public module, with the names of its `__all__` (generated from the "
        "docstrings; the build fails when a public name is missing or has none). "
        "`import ncbf_gym` re-exports the names below from the modules that define them:",
        "",
        "| `ncbf_gym.` name | defined in |",
        "|---|---|",
    ]
    import ncbf_gym

    for attr in ncbf_gym.__all__:
        home = homes[f"ncbf_gym.{attr}"]
        lines.append(f"| {{py:obj}}`{attr} <{home}.{attr}>` | {{py:mod}}`{home}` |")
    for title, names in sections.items():
        lines += ["", f"## {title[0].upper()}{title[1:]}", "", "```{toctree}", ":maxdepth: 1", ""]
        lines += [f"api/{name}" for name in names]
        lines.append("```")
    _write(out / "api.md", "\n".join(lines) + "\n")


def _module_page(name: str, homes: dict[str, str]) -> str:
    """The API page of one module: its own names by ``automodule``, the names it
    re-exports as links to where they are documented."""
    module = importlib.import_module(name)
    names = list(getattr(module, "__all__", ()))
    own = [a for a in names if homes[f"{name}.{a}"] == name and a != "__version__"]
    lines = [name, "=" * len(name), "", f".. automodule:: {name}"]
    lines += (
        [f"   :members: {', '.join(own)}", "   :undoc-members:", "   :show-inheritance:"]
        if own
        else []
    )
    lines.append("")
    if "__version__" in names:
        lines += [".. py:data:: __version__", "", f"   The version, {module.__version__!r}.", ""]
    others = [a for a in names if homes[f"{name}.{a}"] != name]
    if others:
        lines += ["Re-exported here:", ""]
        lines += [f"* :py:obj:`{a} <{homes[f'{name}.{a}']}.{a}>`" for a in others]
        lines.append("")
    return "\n".join(lines)


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


# ---------------------------------------------------------------------- env pages
def _env_pages(out: Path) -> None:
    import gymnasium as gym

    import ncbf_gym  # noqa: F401  (registers the ids)
    from ncbf_gym import registration
    from ncbf_gym.envs.task import EPISODE_COST, OBSERVATION_FIELDS
    from ncbf_gym.filter import presets
    from ncbf_gym.lead import LEAD_PROFILES
    from ncbf_gym.params import ACCParams
    from ncbf_gym.wrappers import WRAPPER_OPTIONS

    p = ACCParams()
    preset_of = {env_id: name for name, env_id in registration.PRESET_IDS.items()}
    preset_of[registration.ACC_HIGHWAY_ID] = "none"
    preset_of[registration.ACC_HIGHWAY_NCBF_ID] = "ncbf"
    index = [
        "# Environments",
        "",
        "Every id that `import ncbf_gym` registers, one page each (generated from the "
        "registry and from an instance of each env, so they cannot drift from the code). "
        "The pre-filtered ids are one filter preset each ({doc}`/filter`).",
        "",
        "| id | filter preset | what the filter is |",
        "|---|---|---|",
    ]
    toc = []
    for env_id in registration.ENV_IDS:
        spec = gym.spec(env_id)
        preset = preset_of[env_id]
        slug = env_id.split("/")[1]
        env = gym.make(env_id)
        obs, _ = env.reset(seed=0)
        _, _, _, _, info = env.step(env.action_space.sample())
        unwrapped = env.unwrapped
        space = env.observation_space
        filt = presets.FILTERS[preset]
        label = presets.FILTER_DESCRIPTIONS[preset]
        index.append(f"| [`{env_id}`]({slug}.md) | `{preset}` | {label} |")
        toc.append(slug)
        lines = [
            f"# `{env_id}`",
            "",
            f"{_inner(unwrapped).__doc__.strip().splitlines()[0].rstrip('.')} "
            f"({{py:class}}`{_inner(unwrapped).__module__}.{_inner(unwrapped).__name__}`"
            + (f", behind the filter preset `{preset}`)." if filt is not None else ", unfiltered).")
            + "",
            "",
            "| | |",
            "|---|---|",
            f"| entry point | `{spec.entry_point}` |",
            f"| registered keywords | `{json.dumps(spec.kwargs)}` |",
            f"| episode length | {spec.max_episode_steps} steps of {p.dt} s "
            "(`max_episode_steps`) |",
            f"| filter preset | `{preset}`: {label} |",
        ]
        if filt is not None:
            lines.append(
                f"| barrier, guard | `{filt['barrier']}`, `{filt['guard']}` "
                "(`SafetyFilter` names, {doc}`/filter`) |"
            )
        vector = registration.VECTOR_ENTRY_POINTS.get(env_id)
        lines.append(
            "| vector env | "
            + (
                f'`gym.make_vec("{env_id}", num_envs=N, vectorization_mode='
                f'"vector_entry_point")`: `{vector}` |'
                if vector
                else "Gymnasium's default vectorisation (one simulation per env) |"
            )
        )
        lines += [
            "",
            "## Action space",
            "",
            f"`{env.action_space}`: the traction force, mapped linearly from `[-1, 1]` "
            f"onto `[-cd M g, ca M g]` = `[{p.u_min:.1f}, {p.u_max:.1f}]` N; an action "
            "outside the box is clipped and flagged in `info['action_clipped']`.",
            "",
            "## Observation space",
            "",
            f"`{space.__class__.__name__}({space.dtype}, {space.shape})`, physical units:",
            "",
            "| index | name | meaning | low | high | unit |",
            "|---|---|---|---|---|---|",
        ]
        for i, (name, meaning, unit) in enumerate(OBSERVATION_FIELDS):
            lines.append(
                f"| {i} | `{name}` | {meaning} | {space.low[i]:.4g} | {space.high[i]:.4g} "
                f"| {unit} |"
            )
        lines += [
            "",
            f"First observation of `reset(seed=0)`: `{[round(float(x), 3) for x in obs]}`.",
            "",
            "## Reward, cost, termination",
            "",
            f"Reward per step `1 - min(1, ((v - vT) / max(vT, 1 m/s))^2) - 0.1 (u / max(ca, "
            f"cd) M g)^2` with `vT` = {p.vT} m/s; cost `info['cost']` = 1 when the gap is "
            f"below `a0` = {p.a0} m, with its running sum `info['{EPISODE_COST}']`; the "
            "episode terminates on a collision (gap <= 0) and is truncated at the episode "
            "length ({py:class}`ncbf_gym.envs.task.ACCTask`).",
            "",
            "## `info` after a step",
            "",
            ", ".join(f"`{k}`" for k in info)
            + (
                " (the `safety/` keys: {doc}`the safety record </filter>`)."
                if any(k.startswith("safety/") for k in info)
                else "."
            ),
            "",
            "## Parameters",
            "",
            "`gym.make` keywords: "
            + ", ".join(f"`{k}`" for k in _keywords(spec.entry_point, unwrapped))
            + "; `lead` is one of "
            + ", ".join(f"`{name}`" for name in LEAD_PROFILES)
            + " ({py:mod}`ncbf_gym.lead`), a mapping of overrides or a callable.",
        ]
        if filt is not None:
            lines.append(
                "The filter's keywords: "
                + ", ".join(f"`{k}`" for k in WRAPPER_OPTIONS)
                + " ({py:class}`ncbf_gym.wrappers.SafetyFilterWrapper`)."
            )
        lines += [
            "",
            "## Example",
            "",
            "```python",
            "import gymnasium as gym",
            "import ncbf_gym  # registers the ids",
            "",
            f'env = gym.make("{env_id}")',
            "obs, info = env.reset(seed=0)",
            "obs, reward, terminated, truncated, info = env.step(env.action_space.sample())",
            "```",
        ]
        env.close()
        _write(out / "envs" / f"{slug}.md", "\n".join(lines) + "\n")
    index += ["", "```{toctree}", ":hidden:", "", *toc, "```"]
    _write(out / "envs" / "index.md", "\n".join(index) + "\n")


def _inner(unwrapped: Any) -> type:
    """The env class behind an id (inside the filter of a pre-filtered one:
    ``FilteredEnv.filtered`` is the wrapper)."""
    inner = unwrapped.filtered.env.unwrapped if hasattr(unwrapped, "filtered") else unwrapped
    return type(inner)


def _keywords(entry_point: Any, unwrapped: Any) -> list[str]:
    """The keyword arguments of the env class behind an id."""
    cls = _inner(unwrapped)
    params = inspect.signature(cls.__init__).parameters
    return [k for k in params if k not in ("self", "kwargs", "config")] + (
        ["config"] if "config" in params else []
    )


# ---------------------------------------------------------------------- filter tables
def _filter_tables(out: Path) -> None:
    from ncbf_gym.filter import presets, record

    lines = ["| key | unit | meaning |", "|---|---|---|"]
    for f in record.STEP_FIELDS:
        lines.append(f"| `{f.name}` | {f.unit} | {f.meaning} |")
    lines += ["", "Episode totals (running, every step):", ""]
    lines += ["| key | unit | meaning |", "|---|---|---|"]
    for f in record.EPISODE_FIELDS:
        lines.append(f"| `{f.name}` | {f.unit} | {f.meaning} |")
    _write(out / "record.md", "\n".join(lines) + "\n")
    rows = ["| preset | barrier | guard | what it is |", "|---|---|---|---|"]
    for name, chosen in presets.FILTERS.items():
        barrier, guard = (chosen["barrier"], chosen["guard"]) if chosen else ("-", "-")
        rows.append(f"| `{name}` | `{barrier}` | `{guard}` | {presets.FILTER_DESCRIPTIONS[name]} |")
    _write(out / "presets.md", "\n".join(rows) + "\n")


def generate(app: Sphinx) -> None:
    """Write the generated pages (``builder-inited``; not with ``ncbf_reference = False``)."""
    if not app.config.ncbf_reference:
        return
    out = Path(app.srcdir) / GENERATED
    _api_pages(out)
    _env_pages(out)
    _filter_tables(out)


# ---------------------------------------------------------------------- snippets
class RunDirective(SphinxDirective):
    """``ncbf-run``: execute the Python code of the block now and show it with its output.

    Each page has one namespace (later blocks see the names of earlier ones) and one
    scratch folder, the working directory while its blocks run (files they write land
    there). An exception fails the build with the traceback.
    """

    has_content = True
    option_spec: ClassVar[dict[str, Any]] = {"hide-output": directives.flag}

    def run(self) -> list[nodes.Node]:
        code = "\n".join(self.content)
        shown = [nodes.literal_block(code, code, language="python")]
        if not self.config.ncbf_run_snippets:
            return shown
        data = self.env.temp_data
        namespace = data.setdefault("ncbf_run_namespace", {"__name__": "__docs__"})
        folder = data.setdefault("ncbf_run_folder", tempfile.mkdtemp(prefix="ncbf-docs-"))
        buffer = io.StringIO()
        here = os.getcwd()
        try:
            os.chdir(folder)
            with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
                exec(compile(code, f"<{self.env.docname}:{self.lineno}>", "exec"), namespace)
        except Exception:
            message = f"the snippet failed:\n{code}\n{traceback.format_exc()}"
            return [self.state.document.reporter.error(message, line=self.lineno)]
        finally:
            os.chdir(here)
        printed = buffer.getvalue().rstrip()
        if printed and "hide-output" not in self.options:
            output = nodes.literal_block(printed, printed, classes=["ncbf-output"])
            output["language"] = "text"
            shown.append(output)
        return shown


# ---------------------------------------------------------------------- checks
def check_reference(app: Sphinx, env: Any) -> None:
    """Warn (an error under ``-W``) for a public name that the API reference misses or
    that has no docstring (``env-check-consistency``; not with ``ncbf_reference = False``)."""
    if not app.config.ncbf_reference:
        return
    documented = set(env.get_domain("py").objects)
    for public, home in sorted(public_names().items()):
        attr = public.rsplit(".", 1)[1]
        target = f"{home}.{attr}"
        if not _has_doc(home, attr):  # autodoc leaves out data without a docstring
            logger.warning("public name %s has no docstring (%s.%s)", public, home, attr)
        elif target not in documented:
            logger.warning("public name %s is not in the API reference", public)


def _has_doc(module_name: str, attr: str) -> bool:
    module = importlib.import_module(module_name)
    obj = getattr(module, attr)
    if _is_definition(obj):
        return bool((inspect.unwrap(obj).__doc__ or "").strip())
    if attr == "__version__":
        return True
    try:
        docs = ModuleAnalyzer.for_module(module_name).find_attr_docs()
    except Exception:
        return False
    return any(key[1] == attr for key in docs)


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_config_value("ncbf_run_snippets", True, "env", [bool, int])
    app.add_config_value("ncbf_reference", True, "env", [bool])
    app.connect("builder-inited", generate)
    app.connect("env-check-consistency", check_reference)
    app.add_directive("ncbf-run", RunDirective)
    return {"version": "1", "parallel_read_safe": False, "parallel_write_safe": True}
