"""Leader, monitor, recorder and visualisation nodes, the scenario runner and replay, and the formation CLI."""
import glob
from setuptools import find_packages, setup

package_name = 'formation_coordinator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/ is a symlink to the workspace's top-level config/ (setuptools needs relative paths).
        ('share/' + package_name + '/config', sorted(glob.glob('config/*.yaml') + glob.glob('config/*.json'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Formation control maintainers',
    maintainer_email='maintainers@formation-control.org',
    description='Leader, monitor, recorder and visualisation nodes, the scenario runner and replay, and the '
                'formation CLI.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'leader = formation_coordinator.nodes.leader:main',
            'monitor = formation_coordinator.nodes.monitor:main',
            'recorder = formation_coordinator.nodes.recorder:main',
            'markers = formation_coordinator.nodes.markers:main',
            'live_view = formation_coordinator.nodes.live_view:main',
            'fuzzer = formation_coordinator.nodes.fuzzer:main',
            'formation = formation_coordinator.cli:main',
        ],
    },
)
