"""ament_python package set-up for chaos_patrol."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'chaos_patrol'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/config/maps', glob('config/maps/*.yaml') +
         glob('config/maps/*.pgm')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyserial', 'PyYAML', 'matplotlib',
                      'Pillow'],
    zip_safe=True,
    maintainer='chaos_patrol developers',
    maintainer_email='chaos-patrol@example.org',
    description='Secure chaotic patrol paths followed by a type-3 fuzzy fractional '
                'predictive controller, with a simulated base and a serial bridge.',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis']},
    entry_points={
        'console_scripts': [
            'reference_node = chaos_patrol.nodes.reference_node:main',
            'controller_node = chaos_patrol.nodes.controller_node:main',
            'sim_base_node = chaos_patrol.nodes.sim_base_node:main',
            'serial_bridge_node = chaos_patrol.nodes.serial_bridge_node:main',
            'patrol_sim = chaos_patrol.patrol_sim:main',
            'chaos_patrol_keygen = chaos_patrol.keygen:main',
            'chaos_patrol_eval = chaos_patrol.evaluation.cli:main',
            'chaos_patrol_security_eval = chaos_patrol.evaluation.security_cli:main',
            'chaos_patrol_patrol = chaos_patrol.evaluation.patrol_cli:main',
            'robot_emulator = chaos_patrol.link.emulator_cli:main',
        ],
    },
)
