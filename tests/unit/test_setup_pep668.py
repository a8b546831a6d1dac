"""deploy/setup.sh's PEP 668 branch: when is the system Python externally managed, and the .pth that serves it."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "deploy" / "pep668.py"
SETUP = ROOT / "deploy" / "setup.sh"


def pep668() -> ModuleType:
    spec = importlib.util.spec_from_file_location("pep668", SCRIPT)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(("marker", "in_venv", "managed"), [
    (True, False, True),    # Debian 12's /usr/bin/python3
    (False, False, False),  # pyenv, or a Python built from source
    (True, True, False),    # a venv made from the managed Python: PEP 668 says pip may install there
])
def test_externally_managed_needs_the_marker_and_no_venv(tmp_path: Path, marker: bool, in_venv: bool,
                                                         managed: bool) -> None:
    if marker:
        (tmp_path / "EXTERNALLY-MANAGED").write_text("[externally-managed]\nError=use a venv\n")
    assert pep668().externally_managed(tmp_path, in_venv=in_venv) is managed


def test_the_command_line_answers_by_exit_code(tmp_path: Path) -> None:
    in_venv = sys.prefix != sys.base_prefix
    assert subprocess.run([sys.executable, str(SCRIPT), "managed", "--stdlib", str(tmp_path)]).returncode == 1
    (tmp_path / "EXTERNALLY-MANAGED").write_text("")
    rc = subprocess.run([sys.executable, str(SCRIPT), "managed", "--stdlib", str(tmp_path)]).returncode
    assert rc == (1 if in_venv else 0)


def test_the_pth_line_puts_the_venv_packages_and_their_own_pth_first(tmp_path: Path) -> None:
    """A real interpreter reads the line from a site dir; the venv's own .pth (pip's editable install) runs too."""
    venv_site, editable, user_site = tmp_path / "venv-site", tmp_path / "src", tmp_path / "user-site"
    for d in (venv_site, editable, user_site):
        d.mkdir()
    (venv_site / "zz_pegtwin_probe.py").write_text("")
    (editable / "zz_pegtwin_editable.py").write_text("")
    (venv_site / "__editable__.zz.pth").write_text(f"{editable}\n")
    line = subprocess.run([sys.executable, str(SCRIPT), "pth", str(venv_site)], capture_output=True, text=True,
                          check=True).stdout
    (user_site / "pegtwin-venv.pth").write_text(line)
    probe = ("import site, sys; site.addsitedir(sys.argv[1]); import zz_pegtwin_probe, zz_pegtwin_editable; "
             "print(sys.path.index(sys.argv[2]), sys.path.index(sys.argv[3]), len(sys.path))")
    if sys.prefix != sys.base_prefix:  # the line must leave every virtual environment alone
        res = subprocess.run([sys.executable, "-c", probe, str(user_site), str(venv_site), str(editable)],
                             capture_output=True, text=True)
        assert res.returncode != 0 and "zz_pegtwin_probe" in res.stderr
        return
    res = subprocess.run([sys.executable, "-c", probe, str(user_site), str(venv_site), str(editable)],
                         capture_output=True, text=True, check=True)
    venv_at, editable_at, _ = map(int, res.stdout.split())
    assert venv_at == 0 and editable_at == 1, res.stdout


def test_setup_uses_the_venv_only_when_managed_and_installs_the_test_tools() -> None:
    text = SETUP.read_text()
    assert "deploy/pep668.py managed" in text and "-m venv .venv" in text
    assert "PyOpenGL" not in text, "setup.sh must not force PyOpenGL past pyrender's pin"
    for tool in ("mosquitto", "prometheus", "nodejs", "npm", "libosmesa6", "libegl-mesa0", "chromium"):
        assert tool in text, f"setup.sh does not install {tool}"
    assert subprocess.run(["bash", "-n", str(SETUP)]).returncode == 0
