"""Tubes that `holes="auto"` decided one by one (issue 26, item 2): the LV frame 000 as shipped is
capped (its strip cells are too uneven), frame 007 meshed anew is kept on the strip. The library,
`track` and the command line cap the kept one as the other and relax on the sphere; they refused
the pair before ("must share the parameter domain", "different topology")."""

import warnings

import numpy as np
import pytest

import jaxstrain
from tests.align_cases import remesh, scramble
from tests.mesh_fixtures import heart


@pytest.fixture(scope="module")
def pair():
    V0, F0 = heart(0)
    V7, F7 = heart(7)
    W, G = remesh(V7, F7)
    Wm, Gm, _, home = scramble(W, G, np.random.default_rng(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the cap's one line
        ref, dfm = jaxstrain.MeshSurface(V0, F0), jaxstrain.MeshSurface(Wm, Gm)
    assert ref.domain == "sphere" and dfm.domain == "strip" and dfm.holes == "auto"  # the case
    return dict(V0=V0, F0=F0, V7=V7, W=Wm, G=Gm, home=home, ref=ref, dfm=dfm)


def test_one_domain_caps_the_kept_tube():
    from jaxstrain._mesh._caps import MIXED_REASON, one_domain

    V, F = heart(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        capped, kept = jaxstrain.MeshSurface(V, F), jaxstrain.MeshSurface(V, F, holes="keep")
        auto_strip = kept.capped("x")  # a sphere: nothing to change
    assert one_domain([capped, kept]) == [capped, kept]  # holes="keep" is the user's word
    assert one_domain([kept, kept]) == [kept, kept]  # no capped mesh: nothing to match
    assert one_domain([auto_strip, capped]) == [auto_strip, capped]
    assert MIXED_REASON.startswith("holes='auto'")


def test_relax_caps_the_kept_tube_and_transfers_in_input_numbering(pair):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = jaxstrain.relax(pair["ref"], pair["dfm"], throw=False)
    assert result.domain == "sphere" and result.converged and "capped as the other" in result.holes
    assert result.deformed.domain == "sphere" and result.strip is None
    corr = jaxstrain.transfer_correspondence(pair["ref"], pair["dfm"], result)
    xyz = pair["home"](np.asarray(corr.xyz, float))
    assert xyz.shape == pair["V0"].shape
    # the LV's re-meshed pairs land about 5 mm (median) from the template (measured 5.3 mm,
    # 000 -> 008 re-meshed 5.2 mm; the frames' extent is about 80 mm): a real map, not a refusal
    assert np.median(np.linalg.norm(xyz - pair["V7"], axis=1)) < 8.0


def test_relax_says_why_the_kept_tube_could_not_be_capped(pair, monkeypatch):
    """Where capping the kept tube fails, `relax` names the capping's reason (before: it went on to
    "must share the parameter domain" with the reason lost; `track` said it already)."""

    def cannot(self, reason):
        raise ValueError("loop 1 is not a simple closed curve")

    monkeypatch.setattr(type(pair["dfm"]), "capped", cannot)
    with pytest.raises(ValueError, match=r"cannot be capped as the other was \(loop 1 is not a simple"):
        jaxstrain.relax(pair["ref"], pair["dfm"])


def test_track_caps_the_kept_frame(pair):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tr = jaxstrain.track([(pair["V0"], pair["F0"]), (pair["W"], pair["G"])])
    assert tr.all_converged and tr.vertex_xyz.shape == (2,) + pair["V0"].shape


def test_cli_relax_caps_the_kept_tube(pair, tmp_path, capsys):
    from jaxstrain._cli._main import main
    from jaxstrain._cli._parts import heart_frame

    path = tmp_path / "frame7_remeshed.obj"
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in pair["W"])
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in pair["G"]))
    code = main(["relax", str(heart_frame(0)), str(path), "-o", str(tmp_path / "r.npz"), "--no-figure",
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 0 and (tmp_path / "r.npz").exists(), err
