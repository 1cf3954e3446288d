"""The analysis of recorded runs (bag -> arrays -> metrics -> figures, report) and ROS-free sweeps."""

from setuptools import find_packages, setup

package_name = 'formation_analysis'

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
    description='The analysis of recorded runs (bag -> arrays -> metrics -> figures, report) and ROS-free '
                'parameter sweeps on the batch simulator (Dask, CSV + Parquet, phase diagram).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
