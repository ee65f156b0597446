"""Packaging: the ament layout that `ros2 run wmm_control <exe>` needs, from each way of installing.

These tests read files and run installers only; they import no wmm_control / wmm_sim code.
"""

import configparser
import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "wmm_control"
EXECUTABLES = sorted(path.name for path in (REPO / "scripts").iterdir())
# Top-level entries of the work tree that are not package sources (outputs, caches, venvs).
NOT_SOURCES = {".git", ".venv", ".pytest_cache", "build", "install", "log", "bags", "runs", "out"}


def assert_ament_layout(prefix):
    """The files `ros2 run` and ament_index look up under an install prefix."""
    marker = prefix / "share/ament_index/resource_index/packages" / PACKAGE
    assert marker.is_file(), f"missing ament index marker {marker}"
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    for exe in EXECUTABLES:
        path = prefix / "lib" / PACKAGE / exe
        assert path.is_file(), f"missing executable {path}"
        assert os.access(path, os.X_OK), f"{path} is not executable"


def copy_sources(dest):
    """Copy the package sources to ``dest`` (keeping file modes), leaving out outputs and caches."""
    dest.mkdir()
    for entry in REPO.iterdir():
        if entry.name in NOT_SOURCES or entry.name.endswith(".egg-info"):
            continue
        if entry.is_dir():
            shutil.copytree(entry, dest / entry.name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(entry, dest / entry.name)


def installed_here():
    """Whether the interpreter running the tests has a wmm_control distribution installed."""
    show = subprocess.run([sys.executable, "-m", "pip", "show", "--quiet", PACKAGE],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)
    return show.returncode == 0


def test_install_ament_layout_script(tmp_path):
    """tools/install_ament_layout.sh gives a prefix the ament layout, with scripts run by PYTHON.

    Run twice: `make venv` reruns it on an existing venv, and the second run must replace the
    config/models symlinks rather than nest new ones inside them.
    """
    prefix = tmp_path / "prefix"
    for _ in range(2):
        subprocess.run(["bash", str(REPO / "tools/install_ament_layout.sh"), str(prefix), sys.executable],
                       check=True, timeout=60)

    assert_ament_layout(prefix)
    share = prefix / "share" / PACKAGE
    assert (share / "config").resolve() == REPO / "config"
    assert (share / "models").resolve() == REPO / "wmm_sim/models"
    assert not (REPO / "config/config").exists() and not (REPO / "wmm_sim/models/models").exists()
    for exe in EXECUTABLES:
        shebang, _, body = (prefix / "lib" / PACKAGE / exe).read_text().partition("\n")
        interpreter = Path(shebang.removeprefix("#!"))
        assert shebang.startswith("#!") and interpreter == Path(sys.executable), shebang
        assert interpreter.is_file() and os.access(interpreter, os.X_OK)
        assert body == (REPO / "scripts" / exe).read_text().partition("\n")[2]


def test_pip_install_prefix(tmp_path):
    """`pip install --prefix P .` installs the ament layout, the console scripts and the models.

    Also checks that each scripts/<exe> calls the same entry point as the console script of that name,
    and that setup.py and package.xml agree on the version. pip builds in the source tree
    (build/, *.egg-info), so it runs on a copy, not on the work tree others are using.
    Without --ignore-installed, pip would uninstall the running environment's own (editable)
    wmm_control before installing into P: the test checks that it is still installed afterwards.
    """
    source = tmp_path / "src"
    prefix = tmp_path / "prefix"
    copy_sources(source)
    installed_before = installed_here()
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--ignore-installed", "--no-index", "--no-warn-script-location",
                    "--prefix", str(prefix), str(source)],
                   check=True, timeout=240)

    assert_ament_layout(prefix)
    share = prefix / "share" / PACKAGE
    for config in (REPO / "config").glob("*.yaml"):
        assert (share / "config" / config.name).is_file()
    for model in (REPO / "wmm_sim/models").glob("*.xml"):
        assert (share / "models" / model.name).is_file()
    for exe in ["wmm", *EXECUTABLES]:
        assert os.access(prefix / "bin" / exe, os.X_OK), f"missing console script {exe}"

    (dist_info,) = prefix.glob(f"lib/python*/site-packages/{PACKAGE}-*.dist-info")
    for model in (REPO / "wmm_sim/models").glob("*.xml"):
        assert (dist_info.parent / "wmm_sim/models" / model.name).is_file()
    entry_points = configparser.ConfigParser()
    entry_points.read(dist_info / "entry_points.txt")
    for exe in EXECUTABLES:
        module, _, function = entry_points["console_scripts"][exe].partition(":")
        assert function == exe
        assert f"from {module} import {function}\n" in (REPO / "scripts" / exe).read_text()
    metadata = (dist_info / "METADATA").read_text()
    version = ET.parse(REPO / "package.xml").getroot().findtext("version")
    assert f"\nVersion: {version}\n" in metadata
    assert installed_here() == installed_before, "pip --prefix changed the running environment"


def test_setup_py_install_prefix_colcon_style(tmp_path):
    """colcon's `setup.py install --prefix P` (no --symlink-install) gives the same layout as pip."""
    source = tmp_path / "src"
    prefix = tmp_path / "prefix"
    copy_sources(source)
    (source / "build").mkdir()
    subprocess.run([sys.executable, "setup.py", "egg_info", "--egg-base", "build",
                    "build", "--build-base", "build",
                    "install", "--prefix", str(prefix), "--record", str(tmp_path / "install.log"),
                    "--single-version-externally-managed", "install_data"],
                   cwd=source, check=True, timeout=240, stdout=subprocess.DEVNULL)

    assert_ament_layout(prefix)
    for exe in ["wmm", *EXECUTABLES]:
        assert os.access(prefix / "bin" / exe, os.X_OK), f"missing console script {exe}"


def test_package_xml():
    """package.xml is a format-3 manifest of the ament_python package wmm_control."""
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.findtext("export/build_type") == "ament_python"
    assert root.findtext("license") == "Apache-2.0"
    assert "rclpy" in {dep.text for dep in root.iter("exec_depend")}
