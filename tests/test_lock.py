"""The lock (requirements/lock.txt) is current with pyproject.toml and is what is installed;
the checks catch a stale lock and a drifted environment (lock_check.py)."""

import lock_check
import pytest


def test_installed_packages_are_exactly_the_locked_ones():
    assert lock_check.installed_problems() == []


def test_lock_is_current_with_pyproject():
    assert lock_check.currency_problems() == []
    assert lock_check.lock_python() == lock_check.LOCK_PYTHON


def test_torch_is_locked_at_the_cpu_build():
    assert lock_check.locked()["torch"] == "2.13.0+cpu"


def edited_pyproject(tmp_path, old, new):
    text = (lock_check.ROOT / "pyproject.toml").read_text()
    assert old in text
    path = tmp_path / "pyproject.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_dependency_added_without_relocking_is_caught(tmp_path):
    pyproject = edited_pyproject(tmp_path, "dependencies = [\n", 'dependencies = [\n    "rich>=13",\n')
    assert [line for line in lock_check.currency_problems(pyproject) if "rich" in line]


def test_a_narrowed_dependency_is_caught(tmp_path):
    pinned = lock_check.locked()["numpy"]
    pyproject = edited_pyproject(tmp_path, '"numpy>=2.0"', f'"numpy>{pinned}"')
    assert [line for line in lock_check.currency_problems(pyproject) if "numpy" in line]


@pytest.mark.parametrize("change", ["drop", "bump"])
def test_a_lock_that_differs_from_the_installed_set_is_caught(tmp_path, change):
    lines = lock_check.LOCK.read_text().splitlines(keepends=True)
    start = next(i for i, line in enumerate(lines) if line.startswith("scipy=="))
    if change == "drop":
        end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith(" "))
        lines = lines[:start] + lines[end:]
    else:
        lines[start] = "scipy==0.0.1 \\\n"
    lock = tmp_path / "lock.txt"
    lock.write_text("".join(lines))
    assert [line for line in lock_check.installed_problems(lock) if line.startswith("scipy")]
