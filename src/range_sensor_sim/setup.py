"""Range-limited sensor simulator: delivers to each robot the poses within its sensing range delta_i, and publishes the sensing digraph."""

from setuptools import find_packages, setup

package_name = 'range_sensor_sim'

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
    description='Range-limited sensor simulator: delivers to each robot the poses within its sensing range delta_i, and publishes the sensing digraph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'range_sensor_sim = range_sensor_sim.node:main',
        ],
    },
)
