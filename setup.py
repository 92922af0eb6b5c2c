"""The pip build of cyl_locator (the editable install in .venv); colcon on the cell PC builds CMakeLists.txt.

Its console scripts are also the executables CMakeLists.txt installs under lib/cyl_locator.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "cyl_locator"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/sim", glob("config/sim/*.yaml")),
        (f"share/{PACKAGE}/config/sros2", glob("config/sros2/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    package_data={PACKAGE: ["py.typed", "sim/ursim/example_programs/*.script"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cyl_locator developers",
    maintainer_email="dev@cyl-locator.invalid",
    description="Stereo cross-laser location of cylindrical textile parts",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "cyl-sim = cyl_locator.cli.sim:main",
            "cyl-locate = cyl_locator.cli.locate:main",
            "cyl-laser-sim = cyl_locator.cli.laser_sim:main",
            "cyl-ursim = cyl_locator.cli.ursim:main",
            "cyl-demo = cyl_locator.cli.demo:main",
            "cyl-calibrate = cyl_locator.cli.calibrate:main",
            "cyl-cloud = cyl_locator.cli.cloud:main",
            "camera_driver = cyl_locator.nodes.camera_driver:main",
            "locator = cyl_locator.nodes.locator:main",
            "grasp = cyl_locator.nodes.grasp:main",
            "recognizer = cyl_locator.nodes.recognizer:main",
        ],
    },
)
