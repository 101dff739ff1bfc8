from setuptools import setup

package_name = 'tripod_common'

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
    description=("Pure helpers every core uses: parameter validation, stamps and clocks, "
                 "rate schedules, shape checks, quaternions, the input error."),
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
