"""skillformer_ros: SkillFormer skill-progress estimation as ROS 2 Jazzy nodes.

Installs two Python packages: ``skillformer_core`` (pure: no ROS imports) and ``skillformer_ros``
(rclpy nodes and command-line tools). The interface package ``skillformer_msgs`` is built separately
from ``msg_schemas/`` with ament_cmake + rosidl (``make setup`` does both).
"""

from setuptools import find_packages, setup

setup(
    name="skillformer_ros",
    version="0.1.0",
    description="SkillFormer: skill-conditioned visuotactile progress and event estimation for ROS 2 Jazzy",
    packages=find_packages(include=["skillformer_core", "skillformer_core.*", "skillformer_ros", "skillformer_ros.*"]),
    # Encoder weights shipped with the code (skillformer_core/model/shipped_weights.py).
    package_data={"skillformer_core.model": ["weights/*.safetensors"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/skillformer_ros"]),
        ("share/skillformer_ros", ["package.xml"]),
    ],
    python_requires=">=3.10",
    install_requires=[],  # pinned in requirements.txt; see the Makefile
    entry_points={
        "console_scripts": [
            "skillformer-bag = skillformer_ros.bag_cli:main",
            "skillformer-train = skillformer_ros.train_cli:main",
            "skillformer-sync = skillformer_ros.sync_node:main",
            "skillformer-infer = skillformer_ros.infer_node:main",
            "skillformer-launch = skillformer_ros.launch:main",
            "skillformer-planner-example = skillformer_ros.planner_example:main",
        ]
    },
)
