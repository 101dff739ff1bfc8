from setuptools import setup

package_name = 'tripod_loop'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tripod stack maintainers',
    maintainer_email='maintainers@tripod-stack.invalid',
    description=('The per-period loop without ROS (ClosedLoop) and the metrics'
                 ': what tests, benches, sweeps and tuning share.'),
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
