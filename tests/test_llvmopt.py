"""ntrailer_sym.llvmopt: the LLVM level is lowered only inside the block and only from numba's default."""

from __future__ import annotations

import pytest
from numba.core import config

from ntrailer_sym import llvmopt


def test_default_level_lowered_inside_and_restored_after_an_error(monkeypatch):
    monkeypatch.setattr(config, "OPT", config._OptLevel(3))  # numba's default (NUMBA_OPT unset)
    with pytest.raises(RuntimeError):
        with llvmopt.level(2):
            assert int(config.OPT) == 2
            with llvmopt.level(1):  # nested: the outer block's level stays
                assert int(config.OPT) == 2
            raise RuntimeError("compile failed")
    assert int(config.OPT) == 3 and type(config.OPT) is config._OptLevel


@pytest.mark.parametrize("chosen", [0, 1, 2, "max"])
def test_a_level_the_user_chose_is_kept(chosen, monkeypatch):
    monkeypatch.setattr(config, "OPT", config._OptLevel(chosen))
    with llvmopt.level(2):
        assert config.OPT is not None and str(config.OPT) == str(config._OptLevel(chosen))
        assert config.OPT.is_opt_max == (chosen == "max")
