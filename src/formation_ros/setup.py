"""ROS glue shared by every node of the graph: QoS profiles, topic names, message <-> numpy conversion, parameter helpers."""

from setuptools import find_packages, setup

package_name = 'formation_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Formation control maintainers',
    maintainer_email='maintainers@formation-control.org',
    description='ROS glue shared by every node of the graph: QoS profiles, topic names, message <-> numpy conversion, parameter helpers.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
