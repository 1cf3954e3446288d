"""rosbag2 (MCAP) bags without ROS: writer, reader, damaged-MCAP walker, metadata, repair, message definitions."""

from setuptools import find_packages, setup

package_name = 'formation_bag'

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
    description='rosbag2 (MCAP) bags without ROS: writer, reader, damaged-MCAP walker, metadata, repair, '
                'message definitions.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
