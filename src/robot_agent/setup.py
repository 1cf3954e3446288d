"""The per-robot coordination node: sensed neighbours and leader state in, reference (eqs. 4-7) and a tracked simulated robot out."""

from setuptools import find_packages, setup

package_name = 'robot_agent'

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
    description='The per-robot coordination node: sensed neighbours and leader state in, reference (eqs. 4-7) and a tracked simulated robot out.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'robot_agent = robot_agent.node:main',
            'robot_host = robot_agent.host:main',
            'standin_plant = robot_agent.standin_plant:main',
        ],
    },
)
