"""The profiles travel with the package: ``params/*.yaml`` is copied into the built package as
``rfstudy/profiles/`` (so a plain ``pip install .`` finds them; a checkout reads ``params/``
itself, see rfstudy.core.params.PARAMS_DIR). Everything else is in pyproject.toml."""
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithProfiles(build_py):
    def run(self):
        super().run()
        dest = Path(self.build_lib) / "rfstudy" / "profiles"
        self.mkpath(str(dest))
        for f in sorted(Path(__file__).resolve().parent.joinpath("params").glob("*.yaml")):
            self.copy_file(str(f), str(dest / f.name))


setup(cmdclass={"build_py": BuildWithProfiles})
