from glob import glob

from setuptools import setup

package_name = 'tripod_bringup'
SUBPACKAGES = ('launch', 'recording', 'analysis', 'sweep', 'view')

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name] + [f'{package_name}.{sub}' for sub in SUBPACKAGES],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the parameter files (package data of tripod_bringup, the repository's config/ links
        # here), where tripod-launch finds them in a colcon install (launch.default_config_dir)
        ('share/' + package_name + '/config', sorted(glob(package_name + '/config/*.yaml'))),
        # tripod-tune's gains (issue 27): the law files, the others linked to config/
        ('share/' + package_name + '/config/tuned',
         sorted(glob(package_name + '/config/tuned/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tripod stack maintainers',
    maintainer_email='maintainers@tripod-stack.invalid',
    description=("Launcher, MCAP recorder and player, offline analysis and plots for "
                 "the tripod stack."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = tripod_bringup.recording.recorder_node:main',
            'player_node = tripod_bringup.recording.player_node:main',
            'tripod-record = tripod_bringup.recording.recorder_node:cli_main',
            'tripod-play = tripod_bringup.recording.player_node:cli_main',
            'tripod-analyze = tripod_bringup.analysis.report:cli_main',
            'tripod-view = tripod_bringup.view.view_node:cli_main',
            'view_node = tripod_bringup.view.view_node:main',
            'tripod-launch = tripod_bringup.launch.main:main',
            'tripod-demo = tripod_bringup.demo:main',
            'tripod-sweep = tripod_bringup.sweep.run:main',
            'tripod-tune = tripod_bringup.sweep.tune:main',
        ],
    },
)
