"""The record store: size of a record, growth, views."""
import numpy as np

from ilv_engine.ilv.records import BYTES_PER_RECORD, FIELDS, Records

# by hand: position, normal, sigma, light_vector, irradiance, caustic, glossy_magnitude: 7 x 3 float32;
# gradient 3 x 3 float32; d_avg, radius, reach, curvature float32; material, created, uses int32;
# the nearest wall's plane 4 float32; the irradiance change rate float32; gathers int32 (refresh);
# the bounce-limit shares 12 uint8
HAND_BYTES = 7 * 3 * 4 + 9 * 4 + 4 * 4 + 4 * 4 + 4 * 4 + 4 + 12


def random_fields(rng, k):
    out = {}
    for name, (shape, dt) in FIELDS.items():
        if np.dtype(dt).kind == "f":
            out[name] = rng.normal(size=(k,) + shape).astype(dt)
        else:
            out[name] = rng.integers(-1000, 1000, size=(k,) + shape).astype(dt)
    return out


def test_bytes_per_record():
    assert HAND_BYTES == 184
    assert BYTES_PER_RECORD <= 200
    rec = Records()
    # the sum of the sizes of the arrays actually allocated per record
    rec.append(**random_fields(np.random.default_rng(0), 3))
    allocated = sum(getattr(rec, name)[0].nbytes for name in FIELDS)
    assert BYTES_PER_RECORD == allocated
    assert rec.nbytes == 3 * BYTES_PER_RECORD
    # the fields documented in records.py, 184 bytes
    assert set(FIELDS) == {"position", "normal", "sigma", "light_vector", "irradiance", "gradient", "caustic",
                           "glossy_magnitude", "wall", "d_avg", "radius", "reach", "curvature", "material", "created",
                           "uses", "gathers", "change_rate", "budget"}
    assert BYTES_PER_RECORD == HAND_BYTES


def test_append_grows_and_keeps_data():
    rng = np.random.default_rng(1)
    rec = Records(capacity=8)
    assert len(rec) == 0
    for name in FIELDS:
        assert len(getattr(rec, name)) == 0
    batches = [random_fields(rng, k) for k in (1, 5, 700, 1000, 3, 2500)]
    total = 0
    for batch in batches:
        k = len(batch["position"])
        ids = rec.append(**batch)
        np.testing.assert_array_equal(ids, np.arange(total, total + k))
        total += k
        assert len(rec) == total
        for name, (shape, dt) in FIELDS.items():
            view = getattr(rec, name)
            assert view.shape == (total,) + shape and view.dtype == dt
    for name in FIELDS:
        expected = np.concatenate([b[name] for b in batches])
        np.testing.assert_array_equal(getattr(rec, name), expected)
    assert rec.nbytes == total * BYTES_PER_RECORD


def test_missing_fields_are_zero_and_views_write_through():
    rec = Records()
    rec.append(position=np.ones((4, 3), np.float32), radius=np.full(4, 0.5, np.float32))
    np.testing.assert_array_equal(rec.irradiance, 0.0)
    np.testing.assert_array_equal(rec.gradient, 0.0)
    np.testing.assert_array_equal(rec.uses, 0)
    np.testing.assert_array_equal(rec.radius, 0.5)
    rec.uses[[1, 3]] += 2  # the cache counts uses through the view
    np.testing.assert_array_equal(rec.uses, [0, 2, 0, 2])
    # growth keeps the written values
    rec.append(position=np.zeros((3000, 3), np.float32))
    np.testing.assert_array_equal(rec.uses[:4], [0, 2, 0, 2])
    np.testing.assert_array_equal(rec.radius[:4], 0.5)
    np.testing.assert_array_equal(rec.radius[4:], 0.0)


def test_missing_fields_are_zero_after_clear():
    """``append`` promises zeros for missing fields, also for slots that held records before ``clear``."""
    rec = Records()
    rec.append(position=np.ones((4, 3), np.float32), radius=np.full(4, 0.5, np.float32),
               uses=np.full(4, 9, np.int32))
    rec.clear()
    assert len(rec) == 0 and len(rec.position) == 0 and rec.nbytes == 0
    rec.append(position=np.full((2, 3), 7.0, np.float32))
    np.testing.assert_array_equal(rec.position, 7.0)
    np.testing.assert_array_equal(rec.radius, 0.0)
    np.testing.assert_array_equal(rec.uses, 0)

