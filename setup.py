from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ehfls_ros"

setup(
    name=PACKAGE,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
    ],
    package_data={PACKAGE: ["py.typed"]},
    install_requires=["setuptools", "numpy", "scipy", "PyYAML", "rosbags", "matplotlib", "mcap",
                      "foxglove-sdk"],
    zip_safe=True,
    maintainer="ehfls developers",
    maintainer_email="dev@ehfls.local",
    description="Emulated electro-hydraulic force loading test rig on ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "ehfls = ehfls_ros.cli:main",
            # the nodes, for `ros2 run ehfls_ros NODE` (installed into lib/ehfls_ros)
            "plant_sim = ehfls_ros.nodes.plant_sim:main",
            "view = ehfls_ros.nodes.view:main",
            "disturbance_actuator = ehfls_ros.nodes.disturbance_actuator:main",
            "reference_generator = ehfls_ros.nodes.reference_generator:main",
            "controller = ehfls_ros.nodes.controller:main",
            "metrics = ehfls_ros.nodes.metrics:main",
            "bag_recorder = ehfls_ros.nodes.bag_recorder:main",
        ],
        # the force control laws: the paper's four register as any plugin does (core/laws.py)
        "ehfls_ros.controllers": [
            "pid_vf = ehfls_ros.core.builtin_laws:PID_VF",
            "backstepping = ehfls_ros.core.builtin_laws:BACKSTEPPING",
            "abc = ehfls_ros.core.builtin_laws:ABC",
            "nafbc = ehfls_ros.core.builtin_laws:NAFBC",
        ],
    },
)
