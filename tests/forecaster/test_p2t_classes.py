"""Issue 14, every agent class: the class input of the generator, class windows in TrajNet format,
and the class reaching a class-aware forecaster from ``forecaster eval`` and from the testbed loop."""

import numpy as np
import pytest
import torch

from forecaster.api import ClassAwareForecaster, Prediction, safe_predict
from forecaster.models.p2t.generator import GeneratorConfig, TrajectoryGenerator, class_index
from forecaster.models.p2t.train import WEIGHTS_DIR

WEIGHTS_CLASSES = WEIGHTS_DIR / "p2t_generator_classes.pt"

torch.set_num_threads(1)


class RecordingForecaster(ClassAwareForecaster):
    """Predicts standing still and remembers the classes it was given."""

    name = "recording"
    needs_scene = False

    def __init__(self):
        self.seen: list = []

    def predict(self, history, scene, classes=None):
        self.seen.append(None if classes is None else list(classes))
        n = len(history)
        return Prediction(np.repeat(history[:, -1][:, None, None], 12, axis=2), np.ones((n, 1)))


def test_class_index_and_unknown_class():
    assert class_index(["Pedestrian", "biker", "Bus"]).tolist() == [0, 1, 5]
    with pytest.raises(ValueError, match=r"unknown agent class\(es\) \['robot'\]; expected one of \['Pedestrian'"):
        class_index(["Biker", "robot"])


@torch.no_grad()
def test_zero_class_embedding_decodes_exactly_as_the_class_free_generator():
    # a class-free generator with non-zero output weights, loaded into a class-aware one: the new
    # embedding starts at zero, so every class decodes the same as before (the fine-tuning's start)
    torch.manual_seed(0)
    old = TrajectoryGenerator(GeneratorConfig())
    torch.nn.init.normal_(old.out.weight, std=0.1)
    new = TrajectoryGenerator(GeneratorConfig(classes=6))
    missing, unexpected = new.load_state_dict(old.state_dict(), strict=False)
    assert missing == ["class_emb.weight"] and not unexpected
    hist = torch.cumsum(torch.full((3, 8, 2), 0.3), 1)
    cv, agent = torch.full((3, 2), 0.3), torch.arange(3)
    xy = torch.randn(3, 5, 2)
    feats, mask, z = torch.randn(3, 5, GeneratorConfig().features), torch.ones(3, 5, dtype=torch.bool), torch.randn(3, 8)
    ref, _ = old(hist, cv, agent, xy, feats, mask, z)
    for cls in (None, torch.tensor([0, 1, 4])):
        out, _ = new(hist, cv, agent, xy, feats, mask, z, cls)
        assert torch.allclose(out, ref, atol=1e-6)
    new.class_emb.weight[1] = 1.0  # a trained biker embedding moves bikers only
    out, _ = new(hist, cv, agent, xy, feats, mask, z, torch.tensor([0, 1, 0]))
    assert torch.allclose(out[[0, 2]], ref[[0, 2]], atol=1e-6) and not torch.allclose(out[1], ref[1], atol=1e-3)


def test_trajnet_csv_label_column(tmp_path, sdd_root):
    from forecaster.data.trajnet import TrajnetFormatError, read_trajnet_csv

    def write(name, labels):
        rows = ["metaId,sceneId,trackId,frame,x,y,label"]
        for m, lab in enumerate(labels):
            rows += [f"{m},gates_8,{m},{12 * t},{100 + t},{200 + m},{lab[t] if isinstance(lab, list) else lab}" for t in range(20)]
        p = tmp_path / name
        p.write_text("\n".join(rows) + "\n")
        return p

    s = read_trajnet_csv(write("ok.csv", ["Biker", "Car"]), sdd_root)
    assert s.classes.tolist() == ["Biker", "Car"] and s.select(np.array([1])).classes.tolist() == ["Car"]
    with pytest.raises(TrajnetFormatError, match=r"two\.csv: metaId 0 has several labels \['Biker', 'Pedestrian'\]"):
        read_trajnet_csv(write("two.csv", [["Biker"] * 10 + ["Pedestrian"] * 10]), sdd_root)
    with pytest.raises(TrajnetFormatError, match=r"odd\.csv: label\(s\) \['Horse'\] are not SDD classes"):
        read_trajnet_csv(write("odd.csv", ["Horse"]), sdd_root)


@pytest.mark.sdd
def test_class_window_csvs_carry_their_class_and_eval_passes_it(sdd_root, tmp_path):
    from forecaster.data.class_windows import write_class_csvs
    from forecaster.data.trajnet import read_trajnet_csv
    from forecaster.evaluate import predict_samples

    counts = write_class_csvs(["gates_8"], tmp_path, sdd_root)
    assert counts["Car"] > 0 and counts["Biker"] > 0
    bikers = read_trajnet_csv(tmp_path / "biker.csv", sdd_root)
    assert len(bikers) == counts["Biker"] and set(bikers.classes) == {"Biker"}
    rec = RecordingForecaster()
    predict_samples(rec, bikers.select(np.arange(3)), sdd_root)
    assert rec.seen == [["Biker"] * 3]


def test_safe_predict_gives_classes_to_class_aware_forecasters_only():
    rec = RecordingForecaster()
    hist = np.cumsum(np.ones((2, 8, 2)), 1)
    safe_predict(rec, hist, None, classes=np.array(["Biker", "Car"]))
    safe_predict(rec, hist, None)
    assert rec.seen == [["Biker", "Car"], None]

    class Plain:
        name = "plain"

        def predict(self, history, scene):  # no classes argument: must still be callable
            return Prediction(np.zeros((len(history), 1, 12, 2)), np.ones((len(history), 1)))

    safe_predict(Plain(), hist, None, classes=np.array(["Biker", "Car"]))


@pytest.mark.sdd
def test_the_loop_forecasts_with_each_agents_class(sdd_root):
    from testbed.placement import busiest_line
    from testbed.runs.schedule import forecast_agents
    from testbed.world.sources import make_world

    world = make_world(busiest_line("little_0", sdd_root, duration_s=5.0), sdd_root)
    rec = RecordingForecaster()
    issued = forecast_agents(world, rec, None, radius_m=1e6, max_agents=100)
    snap = world.agents_now()
    by_id = dict(zip(snap.ids.tolist(), snap.classes.tolist()))
    assert rec.seen == [[by_id[i] for i in issued.ids.tolist()]]


def _reach(pred, start):
    return float((np.linalg.norm(pred.trajectories[0, :, -1] - start, axis=-1) * pred.probabilities[0]).sum())


@pytest.mark.sdd
def test_class_input_changes_a_biker_speed_prediction(sdd_root):
    # a biker riding straight at 5 m/s across gates_8 (2 m per 0.4 s step): as a biker, p2t plans on
    # cells scaled by its speed and forecasts it farther, nearer the constant-velocity extrapolation
    # (24 m), than as a pedestrian, whose 1.5 m grid (+-18.75 m) and pedestrian goals hold it back
    from forecaster.data.scenes import scene_context
    from forecaster.models.p2t.forecaster import P2TForecaster

    ctx = scene_context("gates_8", sdd_root)
    start = np.array([30.0, 25.0])
    hist = (start + np.arange(-7, 1)[:, None] * np.array([2.0, 0.0]))[None]
    f = P2TForecaster(k=20, rollouts=100, goals=10)
    ped, bike = (f.predict(hist, ctx, classes=np.array([c])) for c in ("Pedestrian", "Biker"))
    assert abs(_reach(bike, start) - 24.0) < abs(_reach(ped, start) - 24.0) - 2.0, (_reach(bike, start), _reach(ped, start))
    assert np.array_equal(f.predict(hist, ctx).trajectories, ped.trajectories)  # no classes: a pedestrian
    # the fine-tuned generator's class embedding also moves a biker (alone, without the scaled grid)
    emb = P2TForecaster(k=20, rollouts=100, goals=10, weights=WEIGHTS_CLASSES)
    emb.cell_scales = lambda history_m, cls: None
    ped, bike = (emb.predict(hist, ctx, classes=np.array([c])) for c in ("Pedestrian", "Biker"))
    assert not np.allclose(ped.trajectories, bike.trajectories, atol=1e-3)


@pytest.mark.sdd
def test_class_training_windows_come_from_train_videos_and_validation_from_val_videos(sdd_root):
    from forecaster.data.trajnet import VAL_VIDEOS
    from forecaster.models.p2t.class_data import class_samples, class_videos

    train, val = class_videos("train", sdd_root), class_videos("val", sdd_root)
    assert val == ["gates_8"] and not set(train) & set(VAL_VIDEOS) and "gates_4" in train
    assert not {"little_0", "quad_0", "nexus_5"} & set(train + val)  # test videos are never read
    s = class_samples(val, sdd_root, stride=4)
    assert "Pedestrian" not in set(s.classes) and {"Car", "Biker", "Bus"} <= set(s.classes)
    assert np.allclose(np.diff(s.frames, axis=1), 12)


def test_validation_scores_each_class_with_enough_windows_once():
    # one biker window decoded 10 cells off and 30 car windows decoded exactly: the car class alone
    # scores (a class needs MIN_CLASS_WINDOWS windows), the biker is still reported
    from forecaster.models.p2t.dataset import MAX_PATH, GridData
    from forecaster.models.p2t.train_generator import MIN_CLASS_WINDOWS, GenTrainConfig, SplitData, validate

    n, size = 31, 5
    fut = np.zeros((n, 12, 2), np.float32)
    fut[0, :, 0] = 10.0
    paths = np.full((n, MAX_PATH), -1, np.int64)
    paths[:, 0] = size * size // 2
    gd = GridData(np.zeros((n, 6, 20, 20), np.uint8), np.zeros((n, 8, 2), np.float32), fut, np.zeros((n, 2)), np.zeros(n),
                  np.ones(n), np.ones(n), np.full(n, size * size // 2), paths, np.zeros(n, bool), np.array(["x"] * n), np.arange(n))
    plans = np.full((n, 20, 1), size * size // 2, np.int16)
    feats = np.zeros((n, GeneratorConfig().features, size, size), np.float16)
    sd = SplitData(gd, feats, plans, np.array([1] + [4] * (n - 1)))
    r = validate(TrajectoryGenerator(GeneratorConfig(classes=6)), sd, size, GenTrainConfig(k=20, model=GeneratorConfig(classes=6)))
    assert MIN_CLASS_WINDOWS <= 30 and r["per_class"]["Biker"]["n"] == 1
    assert r["per_class"]["Car"]["min_fde_px"] == pytest.approx(0.0, abs=1e-6) and r["score"] == pytest.approx(0.0, abs=1e-6)
    assert r["per_class"]["Biker"]["min_fde_px"] == pytest.approx(10.0, abs=1e-4)


def test_ablation_runs_no_class_only_where_some_window_is_not_a_pedestrian(tmp_path, sdd_root):
    from forecaster.data.trajnet import read_trajnet_csv
    from forecaster.models.p2t.ablate import VARIANTS, default_variants

    rows = ["metaId,sceneId,trackId,frame,x,y,label"]
    for m, lab in enumerate(("Pedestrian", "Biker")):
        rows += [f"{m},gates_8,{m},{12 * t},{100 + t},{200 + m},{lab}" for t in range(20)]
    (tmp_path / "mixed.csv").write_text("\n".join(rows) + "\n")
    mixed = read_trajnet_csv(tmp_path / "mixed.csv", sdd_root)
    assert default_variants(mixed) == tuple(VARIANTS) and "no-class" in VARIANTS
    assert "no-class" not in default_variants(mixed.select(np.array([0])))
