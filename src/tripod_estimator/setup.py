from setuptools import setup

package_name = 'tripod_estimator'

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
    description=("The stance unscented Kalman filter of the tripod (33 states, the "
                 "feet as landmarks) on its noisy sensors."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'estimator_node = tripod_estimator.estimator_node:main'
        ],
    },
)
