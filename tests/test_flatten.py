"""The flattener on small fixture packages: the flattened file behaves as the package does
(Python itself is the oracle), and every refusal names its places."""

import subprocess
import sys
import textwrap

import pytest

from submission.flatten import BuildError, check, flatten


def package(tmp_path, files):
    """Write {relative path: source} under tmp_path; returns tmp_path."""
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    return tmp_path


def flat_text(root, entry="pkg.entry", code="print(main())\n"):
    flat = flatten(entry, root, ("pkg",), entry_code=code)
    lines = flat.imports + flat.body
    check(lines)
    return "\n".join(line.text for line in lines) + "\n" + code, flat


def run(cwd, *args):
    proc = subprocess.run([sys.executable, "-I", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


FAST_ABSENT = {
    "pkg/__init__.py": "from .core import main\n",
    "pkg/_fast.py": """
        import not_a_real_accelerator      # outside the allowed set: the file cannot carry it

        def double(x):
            return 2 * x
        """,
    "pkg/core.py": '''
        """The core: uses the fast path where it exists."""
        import math

        try:
            from ._fast import double
        except ImportError:
            double = None

        from .helpers import describe


        def main():
            # comments survive
            if double is not None:
                value = double(21)
            else:
                value = int(math.sqrt(1764))
            return describe(value)


        def unused():
            return double(1)
        ''',
    "pkg/helpers.py": '''
        class Shape:
            def describe(self, v):
                return f"value {v}"

            def never_called(self):
                return self.secret()


        def describe(value):
            return Shape().describe(value)


        def _unused_helper():
            return 1
        ''',
    "pkg/entry.py": "from pkg import main\n",
}


def test_the_flattened_file_does_what_the_package_does(tmp_path):
    root = package(tmp_path / "src", FAST_ABSENT)
    expected = run(root, "-c", "import sys; sys.path.insert(0, '.')\n"   # no accelerator here
                   "from pkg.entry import main; print(main())")
    text, flat = flat_text(root)
    (tmp_path / "main.py").write_text(text)
    assert run(tmp_path, "main.py") == expected == "value 42\n"
    # The optional branch, the accelerator and what nobody calls are gone; comments stay.
    assert "double" not in text and "_fast" not in text and "not_a_real" not in text
    assert "unused" not in text and "never_called" not in text and "_unused_helper" not in text
    assert "# comments survive" in text and "# --- pkg/core.py ---" in text
    assert "# The core: uses the fast path where it exists." in text     # docstring as comment
    assert flat.modules == ["pkg/helpers.py", "pkg/core.py"]
    assert "pkg/entry.py" in flat.omitted and "pkg/_fast.py" not in flat.modules


def test_a_name_defined_in_two_modules_fails_with_both_places(tmp_path):
    root = package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "def _helper():\n    return 'a'\n\n\ndef fa():\n    return _helper()\n",
        "pkg/b.py": "X = 1\n\n\ndef _helper():\n    return 'b'\n\n\n"
                    "def fb():\n    return _helper()\n",
        "pkg/entry.py": "from .a import fa\nfrom .b import fb\n\n\ndef main():\n"
                        "    return fa() + fb()\n",
    })
    with pytest.raises(BuildError) as info:
        flatten("pkg.entry", root, ("pkg",), entry_code="main()\n")
    message = str(info.value)
    assert "`_helper`" in message and "pkg/a.py:1" in message and "pkg/b.py:4" in message


@pytest.mark.parametrize("source, expected", [
    ("import not_a_real_accelerator\n\n\ndef main():\n    return not_a_real_accelerator.f()\n",
     "imports not_a_real_accelerator"),
    ("def main():\n    return undefined_name\n", "Undefined name `undefined_name`"),
    ("def main():\n    return '" + "x" * 120 + "'\n", "characters (at most 100)"),
    ("def main():\n    return eval('1')\n", "calls eval()"),
])
def test_the_build_refuses_a_wrong_file_and_names_the_line(tmp_path, source, expected):
    root = package(tmp_path, {"pkg/__init__.py": "", "pkg/entry.py": source})
    with pytest.raises(BuildError, match="pkg/entry.py:") as info:
        flat_text(root)
    assert expected in str(info.value)


def test_renaming_a_project_import_is_refused(tmp_path):
    root = package(tmp_path, {"pkg/__init__.py": "", "pkg/a.py": "def f():\n    return 1\n",
                              "pkg/entry.py": "from .a import f as g\n\n\ndef main():\n"
                                              "    return g()\n"})
    with pytest.raises(BuildError, match=r"pkg/entry.py:1: .*renaming"):
        flatten("pkg.entry", root, ("pkg",), entry_code="main()\n")


def test_a_lazy_import_back_is_not_a_cycle(tmp_path):
    # a imports b at module level; b imports a inside a function (as core_ddp.define and
    # core_ddp.codegen do): fine, and a comes first.
    root = package(tmp_path / "src", {
        "pkg/__init__.py": "",
        "pkg/a.py": "from .b import twice\n\n\ndef base():\n    return 21\n\n\n"
                    "def main():\n    return twice()\n",
        "pkg/b.py": "def twice():\n    from .a import base\n    return 2 * base()\n",
        "pkg/entry.py": "from .a import main\n",
    })
    text, flat = flat_text(root)
    assert flat.modules == ["pkg/b.py", "pkg/a.py"]
    (tmp_path / "main.py").write_text(text)
    assert run(tmp_path, "main.py") == "42\n"


ABSTRACT = {
    "pkg/__init__.py": "",
    "pkg/models.py": '''
        class Interface:
            """The interface of a model.

            A paragraph about name(), which is not in the file when every model overrides it.
            """

            def name(self):
                return "?"


        class Model(Interface):
            """What a model is.

            Its defaults: derivatives by finite differences, a long explanation that only
            describes the methods below.
            """

            def derivative(self, x):
                return finite_difference(self.f, x)

            def scale(self):
                return 1.0


        def finite_difference(f, x):
            return (f(x + 1e-6) - f(x - 1e-6)) / 2e-6


        class Square(Model):
            def name(self):
                return "square"

            def f(self, x):
                return x * x

            def derivative(self, x):
                return 2 * x


        class Cube(Model):
            def name(self):
                return "cube"

            def f(self, x):
                return x ** 3

            def derivative(self, x):
                return 3 * x * x

            def scale(self):
                return 2.0 * super().scale()
        ''',
    "pkg/entry.py": '''
        from .models import Cube, Square


        def main():
            return [(m.name(), m.derivative(2.0) * m.scale()) for m in (Square(), Cube())]
        ''',
}


def test_an_abstract_default_that_every_model_overrides_is_left_out(tmp_path):
    root = package(tmp_path / "src", ABSTRACT)
    expected = run(root, "-c", "import sys; sys.path.insert(0, '.')\n"
                   "from pkg.entry import main; print(main())")
    text, _ = flat_text(root)
    (tmp_path / "main.py").write_text(text)
    assert run(tmp_path, "main.py") == expected == "[('square', 4.0), ('cube', 24.0)]\n"
    # Model.derivative is reached by no object (both models override it): it goes, and with
    # it finite_difference; Model.scale is reached through Square and super(): it stays.
    assert "finite_difference" not in text and "def scale(self):\n        return 1.0" in text
    # a class none of whose methods is here keeps its docstring's first line only
    assert '"""The interface of a model."""' in text and "A paragraph about name()" not in text
    assert "a long explanation" in text        # Model keeps scale, so its docstring stays


def test_a_model_that_is_instantiated_keeps_its_defaults(tmp_path):
    files = dict(ABSTRACT)
    files["pkg/entry.py"] = '''
        from .models import Model, Square


        class Line(Model):
            def name(self):
                return "line"

            def f(self, x):
                return 3 * x


        def main():
            return [round(m.derivative(2.0), 4) for m in (Square(), Line())]
        '''
    root = package(tmp_path / "src", files)
    text, _ = flat_text(root)
    (tmp_path / "main.py").write_text(text)
    assert run(tmp_path, "main.py") == "[4.0, 3.0]\n"
    assert "def finite_difference" in text


PICKLED = {
    "pkg/__init__.py": "",
    "pkg/model.py": '''
        class Model:
            def __init__(self):
                self.cache = {"kernel": 1}

            def __getstate__(self):
                state = dict(self.__dict__)
                state["cache"] = None
                return state

            def value(self):
                return 2 if self.cache is None else 1
        ''',
    "pkg/entry.py": '''
        from .model import Model


        def main():
            return Model().value()
        ''',
}


def test_pickling_hooks_go_in_only_where_the_file_pickles(tmp_path):
    root = package(tmp_path / "src", PICKLED)
    text, _ = flat_text(root)
    (tmp_path / "main.py").write_text(text)
    assert run(tmp_path, "main.py") == "1\n" and "__getstate__" not in text
    # the same package read by a file that copies its objects keeps the hook, and Python
    # shows that it runs: the copy has no cache
    code = "import copy\nprint(copy.copy(Model()).value())\n"
    files = dict(PICKLED, **{"pkg/entry.py": "from .model import Model\n"})
    root = package(tmp_path / "copying", files)
    text, _ = flat_text(root, code=code)
    (tmp_path / "copying.py").write_text(text)
    assert "__getstate__" in text and run(tmp_path, "copying.py") == "2\n"
