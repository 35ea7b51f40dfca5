"""The command line answers --version and exits 2 without a command."""

import subprocess
import sys

import dgmp
from dgmp import cli


def test_version_flag_prints_package_version(capsys):
    """`dgmp --version` prints the package version and exits 0."""
    try:
        cli.main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert dgmp.__version__ in capsys.readouterr().out


def test_python_dash_m_without_command_exits_2():
    """`python -m dgmp` with no command prints usage and exits with status 2."""
    proc = subprocess.run([sys.executable, "-m", "dgmp"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "usage" in proc.stderr.lower()
