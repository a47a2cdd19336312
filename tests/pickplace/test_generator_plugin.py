"""A user's own grasp generator, named by import path (module:Name), through the experiment command."""
import json
import textwrap

import numpy as np
import pytest

from pickplace.cli import main
from pickplace.scenario import GraspGeneratorConfig, ScenarioError, load_scenario
from pickplace.sequencer import make_grasp_generator

PLUGIN = textwrap.dedent('''
    import numpy as np
    from grasping.antipodal import AntipodalGenerator


    class TopOnly:
        """The antipodal baseline's grasps that approach within 30 degrees of straight down."""
        calls = []

        def __init__(self):
            self.inner = AntipodalGenerator()

        def predict(self, points_C, segments=None, seed=0, up_C=None):
            TopOnly.calls.append(np.asarray(up_C))
            g = self.inner.predict(points_C, segments, seed=seed, up_C=up_C)
            return g.select(g.X[:, :3, 2] @ -np.asarray(up_C) > np.cos(np.radians(30.0)))


    def no_predict():
        return object()
''')


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    (tmp_path / "my_grasps.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "my_grasps:TopOnly"


def test_experiment_runs_an_imported_generator(plugin, repo, tmp_path, capsys):
    out = tmp_path / "results"
    assert main(["experiment", str(repo / "scenarios" / "experiment_smoke.yaml"), "--generator", plugin,
                 "--executor", "serial", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in open(out / "my_grasps_TopOnly" / "attempts.jsonl")]
    assert rows and all(r["generator"] == plugin for r in rows)
    executed = [r for r in rows if r["record"]["grasp"]]
    assert executed                                              # its grasps were planned and executed
    for r in executed:
        assert np.asarray(r["record"]["grasp"]["X_WG"])[2, 2] < -np.cos(np.radians(30.0)) + 1e-6  # from above
    assert "my_grasps_TopOnly" in (out / "report.md").read_text()
    assert f"{plugin}: success" in capsys.readouterr().out


def test_bad_generator_names(plugin, tmp_path, capsys):
    with pytest.raises(ValueError, match=r"cannot import module 'no_such_module'.*PYTHONPATH"):
        make_grasp_generator(GraspGeneratorConfig(kind="no_such_module:Gen"))
    with pytest.raises(ValueError, match=r"module 'my_grasps' has no 'Missing'"):
        make_grasp_generator(GraspGeneratorConfig(kind="my_grasps:Missing"))
    with pytest.raises(ValueError, match=r"no_predict\(\) returned a object without a predict"):
        make_grasp_generator(GraspGeneratorConfig(kind="my_grasps:no_predict"))
    with pytest.raises(ValueError, match="an import path 'module:Name', got 'my grasps'"):
        make_grasp_generator(GraspGeneratorConfig(kind="my grasps"))
    (tmp_path / "s.yaml").write_text(f"grasp_generator: {{kind: '{plugin}'}}\n")
    assert load_scenario(tmp_path / "s.yaml").grasp_generator.kind == plugin
    (tmp_path / "t.yaml").write_text("grasp_generator: {kind: 'a:b:c'}\n")
    with pytest.raises(ScenarioError, match=r"t.yaml: grasp_generator.kind: expected .* got 'a:b:c'"):
        load_scenario(tmp_path / "t.yaml")
    with pytest.raises(SystemExit):
        main(["experiment", "x.yaml", "--generator", "not a name"])
    assert "argument --generator: expected contact_graspnet, antipodal or an import path" in capsys.readouterr().err


def test_contact_graspnet_uses_the_shipped_rescorer_when_told_to(tmp_path):
    from grasping.rescore import GraspRescorer

    off = make_grasp_generator(GraspGeneratorConfig())
    on = make_grasp_generator(GraspGeneratorConfig(rescore=True))
    assert isinstance(on.rescorer, GraspRescorer) and off.rescorer is None
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        make_grasp_generator(GraspGeneratorConfig(rescore=True, rescorer=str(tmp_path / "nowhere.pt")))
