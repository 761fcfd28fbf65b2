from glob import glob

from setuptools import find_packages, setup

package_name = "sample_consensus"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={
        package_name: ["fastdds_discovery.xml", "fastdds_loopback.xml", "fastdds_udp.xml"]
    },
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        # `ros2 run` and launch_ros look for executables in lib/<package>/: setup.cfg puts the
        # console scripts there for colcon, but a wheel (pip install) only into bin/
        ("lib/" + package_name, glob("scripts/*")),
    ],
    # what one agent, the supervisor and `run` need; the rest are extras, each named by the
    # error of the command that needs it (errors.optional). The README's commands install all.
    install_requires=[
        "setuptools",
        "numpy",
        "scipy",
        "PyYAML",
        "tqdm",
        "threadpoolctl",
    ],
    extras_require={
        "synthesis": ["cvxpy", "clarabel"],
        "plots": ["matplotlib"],
        "bags": ["mcap", "mcap-ros2-support", "rosbags"],
        "all": ["cvxpy", "clarabel", "matplotlib", "mcap", "mcap-ros2-support", "rosbags"],
    },
    zip_safe=True,
    maintainer="sample_consensus maintainers",
    maintainer_email="maintainers@users.noreply.sampleconsensus.example",
    description="Certified sampled-data consensus of double integrators, with rclpy nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sample-consensus = sample_consensus.cli:main",
            "agent = sample_consensus.agent:main",
            "supervisor = sample_consensus.supervisor:main",
            "recorder = sample_consensus.recorder:main",
            "plant = sample_consensus.plant:main",
        ],
    },
)
