"""The library and the command line give the same answer on the same files (issue 26, item 2):
`jaxstrain relax REF DEF -o x.npz` against `relax(MeshSurface(V0, F0), ...)` and
`transfer_correspondence` on the shipped heart frames, holes treated by `MeshSurface` in both."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import jaxstrain
from jaxstrain._cli._inputs import load_mesh
from jaxstrain._cli._main import main
from jaxstrain._cli._parts import heart_frame


# two valve rings; four openings (about 30 s here on 2 shared cores: slow)
@pytest.mark.parametrize("kind", ["LV_ENDOCARDIAL", pytest.param("EPICARDIAL", marks=pytest.mark.slow)])
def test_relax_on_the_command_line_is_the_library(kind, tmp_path, capsys, monkeypatch):
    """The same vertex correspondence, result and iterations. Both run in one process with the
    command line's compile mode (`set_one_shot`: LLVM level 1 for the relaxation): compiled at
    another level the capped LV 000 -> 008 ends elsewhere (measured: 94 iterations, result 4, up
    to 3.5 mm from the level-1 run's 195 iterations, result 0), so only one mode is compared."""
    from jaxstrain._util import mode

    monkeypatch.setattr(mode, "_one_shot", mode.one_shot())  # restored after the test
    a, b = heart_frame(0, kind), heart_frame(8, kind)
    out = tmp_path / "x.npz"
    code = main(["relax", str(a), str(b), "-o", str(out), "--no-figure", "--no-progress", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and mode.one_shot()
    (V0, F0), (V8, _) = load_mesh(a), load_mesh(b)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the caps' and the precision warnings
        ref = jaxstrain.MeshSurface(V0, F0)
        dfm = ref.with_input_vertices(V8)  # frames of one template, as the command line pairs them
        result = jaxstrain.relax(ref, dfm, throw=False)
    corr = jaxstrain.transfer_correspondence(ref, dfm, result)
    assert summary["holes_capped"] == len(ref.repair.cap_loops) > 0
    assert summary["result"] == int(result.result) and summary["iterations"] == list(result.iterations)
    data = np.load(out)
    np.testing.assert_allclose(data["vertex_xyz"], np.asarray(corr.xyz, np.float64), atol=1e-4)
    np.testing.assert_array_equal(data["vertex_face"], np.asarray(corr.face))
    np.testing.assert_array_equal(data["vertex_inside"], np.asarray(corr.inside))
