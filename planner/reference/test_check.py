"""Unit tests of the reference checker's comparison and of the family's determinism.

    python3 -m unittest discover -s planner/reference -p 'test_*.py'
"""

import os
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import check  # noqa: E402
import family  # noqa: E402
import problem  # noqa: E402


class Verdict(unittest.TestCase):
    def test_equal_costs_pass(self):
        self.assertEqual(check.verdict(True, 10.0, 10.0, 10.0), (True, "ok"))

    def test_within_tolerance_passes(self):
        self.assertTrue(check.verdict(True, 10.009, 10.0, 10.0)[0])

    def test_lower_than_the_references_passes(self):
        self.assertTrue(check.verdict(True, 9.0, 10.0, 10.0)[0])

    def test_worse_than_direct_fails(self):
        ok, why = check.verdict(True, 11.0, 10.0, None)
        self.assertFalse(ok)
        self.assertIn("above direct", why)

    def test_worse_than_fmm_fails(self):
        ok, why = check.verdict(True, 10.02, 10.5, 10.0)
        self.assertFalse(ok)
        self.assertIn("above fmm", why)

    def test_no_valid_path_fails(self):
        self.assertFalse(check.verdict(False, 10.0, 10.0, 10.0)[0])
        self.assertFalse(check.verdict(True, None, 10.0, 10.0)[0])
        self.assertFalse(check.verdict(True, float("nan"), 10.0, 10.0)[0])


class Family(unittest.TestCase):
    def test_same_seed_same_cases_and_prefix_stable(self):
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            wa = family.write(7, 10, a)
            wb = family.write(7, 12, b)
            for (na, _, pa), (nb, _, pb) in zip(wa, wb):
                self.assertEqual(na, nb)
                with open(pa) as fa, open(pb) as fb:
                    self.assertEqual(fa.read(), fb.read())
            with tempfile.TemporaryDirectory() as c:
                wc = family.write(8, 10, c)
                with open(wa[0][2]) as fa, open(wc[0][2]) as fc:
                    self.assertNotEqual(fa.read(), fc.read())

    def test_cases_within_the_family_bounds(self):
        with tempfile.TemporaryDirectory() as d:
            cases = family.write(1, 50, d)
            kinds = [k for _, k, _ in cases]
            self.assertEqual(kinds.count("moving_threat"), 10)
            self.assertEqual(kinds.count("moving_target"), 10)
            for _, kind, path in cases:
                p = problem.load(path)
                self.assertTrue(0.1 <= p.k <= 0.9)
                self.assertTrue(1 <= len(p.hills) <= 6)
                self.assertEqual(p.static, kind == "static")
                for h in p.hills:
                    self.assertTrue(20.0 <= h.height <= 60.0 and 5000.0 <= h.width_b <= 20000.0)


if __name__ == "__main__":
    unittest.main()
