from setuptools import setup

package_name = 'tripod_runtime'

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
    description=("The rclpy node runtime every shell shares: parameters, executor and "
                 "spinning, diagnostics counters, the clock guard, graph checks, signals, "
                 "real-time priority."),
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
