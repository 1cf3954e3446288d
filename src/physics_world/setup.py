"""The physics world: the robots' bodies in one MuJoCo world, cmd_vel (Twist) in, odom (Odometry) out."""

from setuptools import find_packages, setup

package_name = 'physics_world'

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
    description='The physics world: the robots\' bodies in one MuJoCo world, cmd_vel (Twist) in, odom (Odometry) out.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'physics_world = physics_world.node:main',
        ],
    },
)
