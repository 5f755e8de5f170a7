from glob import glob

from setuptools import find_packages, setup

PACKAGE = "cvo_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/*.pt"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cvo_ros maintainers",
    maintainer_email="maintainers@cvo-ros.dev",
    description="Online learned visual odometry with lifelong updates (ROS 2 Jazzy).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cvo = cvo_ros.cli:main",
            "vo_node = cvo_ros.nodes.vo_node:main",
            "learner_node = cvo_ros.nodes.learner_node:main",
            "player = cvo_ros.nodes.player:main",
        ],
    },
)
