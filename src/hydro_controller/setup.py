from setuptools import find_packages, setup

package_name = 'hydro_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'hydro_plant', 'hydro_msgs_py'],
    zip_safe=True,
    maintainer='hydro-servo developers',
    maintainer_email='hydro-servo@example.org',
    description='hydro-servo control: pole-placement state feedback design, pump and valve control laws, reference signals, the controller and reference nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = hydro_controller.node:main',
            'reference_node = hydro_controller.reference_node:main'
        ],
    },
)
