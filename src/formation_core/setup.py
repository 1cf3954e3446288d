"""Pure Python + numpy formation-control maths: formation function, reference dynamics, leader paths, sensing digraph, Section 3.1 certificate, batch simulator. No ROS imports."""

from setuptools import find_packages, setup

package_name = 'formation_core'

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
    description='Pure Python + numpy formation-control maths: formation function, reference dynamics, leader paths, sensing digraph, Section 3.1 certificate, batch simulator. No ROS imports.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
