"""The one stderr line while numba compiles: said on a real compile, once, and never on a reuse."""

from numba import njit

from ntrailer_sym.compile_notice import announce_compile


def test_one_line_on_a_compile_none_when_already_compiled(capsys):
    @njit
    def twice(x):
        return 2.0 * x + 1.0

    with announce_compile("the toy kernel"):
        assert twice(1.5) == 4.0
        assert twice(2.5) == 6.0
    first = capsys.readouterr().err.splitlines()
    assert first == [first[0]] and "compiling the toy kernel" in first[0]
    with announce_compile("the toy kernel"):
        twice(3.0)
    assert capsys.readouterr().err == ""
