"""Packaging for the ament_python package ``wmm_control`` (Python packages ``wmm_control``, ``wmm_sim``).

Install scheme — one scheme, the same for colcon and for pip:

* Console scripts (``wmm`` and the four node executables) go where the installer puts scripts:
  ``<prefix>/bin``. So ``wmm`` is on PATH after ``pip install``.
* The four executables that ``ros2 run wmm_control <exe>`` looks up in ``<prefix>/lib/wmm_control/``
  are the small files in ``scripts/``, installed there as *data files*. Each calls the same ``main()``
  as its console script.

There is deliberately no ``setup.cfg`` with ``[install] install_scripts=$base/lib/wmm_control``
(the usual ament_python convention): pip ignores it when it installs from a wheel, so the
``lib/wmm_control`` layout would exist after colcon's ``setup.py install`` but not after
``pip install --prefix``, and with colcon the console scripts would land in ``lib/wmm_control``
beside the data-file scripts of the same names. Data files are installed identically by
``setup.py install --prefix P`` (colcon), ``pip install --prefix P .`` and colcon's symlink install.

``pip install -e .`` installs no data files; ``make venv`` adds the ament layout to ``.venv`` with
``tools/install_ament_layout.sh``.

No ``install_requires``: runtime dependencies are pinned in requirements.txt (PyPI wheels) and
declared in package.xml (rosdep, for a full Jazzy install).
"""

from glob import glob
import os

from setuptools import find_packages, setup

PACKAGE_NAME = "wmm_control"

# The executables `ros2 run wmm_control <exe>` can start; scripts/<exe> calls the same main().
# Each goes through wmm_control.nodes.entry, which installs the exit handlers before the heavy imports.
NODE_ENTRY_POINTS = {exe: f"wmm_control.nodes.entry:{exe}"
                     for exe in ("sim_node", "controller_node", "reference_node", "recorder_node", "stack_node")}


def files(pattern):
    """Files (not folders) matching ``pattern``, sorted so that builds are reproducible."""
    return sorted(path for path in glob(pattern) if os.path.isfile(path))


setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    description="Neural adaptive prescribed-performance control of wheeled mobile manipulators (ROS 2 Jazzy)",
    license="Apache-2.0",
    # The two library packages and their subpackages only: not test/, tools/ or scripts/.
    packages=find_packages(include=["wmm_control", "wmm_control.*", "wmm_sim", "wmm_sim.*"]),
    package_data={"wmm_sim": ["models/*.xml", "models/*.urdf"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
        (f"share/{PACKAGE_NAME}/config", files("config/*.yaml")),
        (f"share/{PACKAGE_NAME}/config/campaigns", files("config/campaigns/*.yaml")),
        (f"share/{PACKAGE_NAME}/config/goals", files("config/goals/*.yaml")),
        (f"share/{PACKAGE_NAME}/models", files("wmm_sim/models/*")),
        (f"lib/{PACKAGE_NAME}", [f"scripts/{exe}" for exe in NODE_ENTRY_POINTS]),
    ],
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "wmm = wmm_control.cli:main",
            *(f"{exe} = {target}" for exe, target in NODE_ENTRY_POINTS.items()),
        ],
    },
)
