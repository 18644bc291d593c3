// The compiled OMPL peer of benchmarks/suite_bench.py: OMPL's C++ planners (Debian's libompl-dev) with a
// compiled state checker (outside every disc inflated by the robot radius) and the exact segment-disc
// motion validator (the arithmetic of iapf_jax.collision), set up as an OMPL user would: SimpleSetup on a
// RealVectorStateSpace(2), the planner's default settings, solve() with a timed termination condition
// (Planner::solve(double t) starts a watchdog thread when t >= 1 s), then simplifySolution() for
// RRTConnect. Built by benchmarks/ompl_cpp_peer.py; reads worlds on stdin, writes one line per world.
//
// stdin:  PLANNER BUDGET_S TOL SEED WORLDS, then per world: SX SY GX GY ROBOT_RADIUS N and N lines X Y R
// stdout: per world: SOLVED SECONDS K X0 Y0 ... X(K-1) Y(K-1)   (SECONDS: solve + simplify)
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <ompl/base/MotionValidator.h>
#include <ompl/base/PlannerTerminationCondition.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/SimpleSetup.h>
#include <ompl/geometric/planners/rrt/RRTConnect.h>
#include <ompl/geometric/planners/rrt/RRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

namespace ob = ompl::base;
namespace og = ompl::geometric;

struct Discs {
  std::vector<double> x, y, r2;  // centres and squared inflated radii
};

static const double *xy(const ob::State *s) { return s->as<ob::RealVectorStateSpace::StateType>()->values; }

class DiscChecker : public ob::StateValidityChecker {
 public:
  DiscChecker(const ob::SpaceInformationPtr &si, const Discs &d) : ob::StateValidityChecker(si), d_(d) {}
  bool isValid(const ob::State *s) const override {
    const double *p = xy(s);
    for (size_t i = 0; i < d_.x.size(); ++i) {
      const double dx = p[0] - d_.x[i], dy = p[1] - d_.y[i];
      if (dx * dx + dy * dy <= d_.r2[i]) return false;
    }
    return true;
  }

 private:
  const Discs &d_;
};

class SegmentValidator : public ob::MotionValidator {
 public:
  SegmentValidator(const ob::SpaceInformationPtr &si, const Discs &d) : ob::MotionValidator(si), d_(d) {}

  // the exact test: the closest point of the segment to each centre, outside the inflated disc
  bool checkMotion(const ob::State *s1, const ob::State *s2) const override {
    const double *a = xy(s1), *b = xy(s2);
    const double dx = b[0] - a[0], dy = b[1] - a[1], dd = dx * dx + dy * dy;
    for (size_t i = 0; i < d_.x.size(); ++i) {
      const double wx = d_.x[i] - a[0], wy = d_.y[i] - a[1];
      double t = dd > 0 ? (wx * dx + wy * dy) / dd : 0.0;
      t = t < 0 ? 0 : (t > 1 ? 1 : t);
      const double px = wx - t * dx, py = wy - t * dy;
      if (px * px + py * py <= d_.r2[i]) {
        invalid_++;
        return false;
      }
    }
    valid_++;
    return true;
  }

  // with the last valid state: the first contact along the segment (the entry into the nearest disc)
  bool checkMotion(const ob::State *s1, const ob::State *s2, std::pair<ob::State *, double> &last) const override {
    if (checkMotion(s1, s2)) return true;
    const double *a = xy(s1), *b = xy(s2);
    const double dx = b[0] - a[0], dy = b[1] - a[1], dd = dx * dx + dy * dy;
    double first = 1.0;
    for (size_t i = 0; i < d_.x.size(); ++i) {  // |a + t d - c|^2 = r^2, the smaller root in [0, 1]
      const double wx = a[0] - d_.x[i], wy = a[1] - d_.y[i];
      const double bq = wx * dx + wy * dy, cq = wx * wx + wy * wy - d_.r2[i];
      const double disc = bq * bq - dd * cq;
      if (dd <= 0 || disc < 0) continue;
      const double t = (-bq - std::sqrt(disc)) / dd;
      if (t >= 0 && t < first) first = t;
      if (cq <= 0) first = 0;  // s1 itself inside (never, for a valid s1)
    }
    last.second = first > 1e-9 ? first - 1e-9 : 0.0;
    if (last.first != nullptr) si_->getStateSpace()->interpolate(s1, s2, last.second, last.first);
    return false;
  }

 private:
  const Discs &d_;
};

int main() {
  std::ios::sync_with_stdio(false);
  std::string planner;
  double budget, tol;
  unsigned long seed;
  size_t worlds;
  if (!(std::cin >> planner >> budget >> tol >> seed >> worlds)) {
    std::fprintf(stderr, "peer: expected PLANNER BUDGET_S TOL SEED WORLDS on stdin\n");
    return 2;
  }
  if (planner != "rrtconnect" && planner != "rrtstar") {
    std::fprintf(stderr, "peer: unknown planner %s (rrtconnect, rrtstar)\n", planner.c_str());
    return 2;
  }
  std::cout << std::setprecision(17);
  ompl::msg::setLogLevel(ompl::msg::LOG_ERROR);
  ompl::RNG::setSeed(seed);  // before the first sample (once per process), as the Python peer does
  for (size_t w = 0; w < worlds; ++w) {
    double sx, sy, gx, gy, robot;
    size_t n;
    if (!(std::cin >> sx >> sy >> gx >> gy >> robot >> n)) {
      std::fprintf(stderr, "peer: world %zu is cut short\n", w);
      return 2;
    }
    Discs d;
    for (size_t i = 0; i < n; ++i) {
      double x, y, r;
      if (!(std::cin >> x >> y >> r)) {
        std::fprintf(stderr, "peer: world %zu: obstacle %zu is cut short\n", w, i);
        return 2;
      }
      const double rr = r + robot;
      if (rr > 0) {
        d.x.push_back(x);
        d.y.push_back(y);
        d.r2.push_back(rr * rr);
      }
    }
    auto space = std::make_shared<ob::RealVectorStateSpace>(2);
    ob::RealVectorBounds bounds(2);  // the field with room for a detour past a wall's end (ompl_peer.BOUNDS)
    bounds.setLow(0, -2.0);
    bounds.setHigh(0, 12.0);
    bounds.setLow(1, -4.0);
    bounds.setHigh(1, 14.0);
    space->setBounds(bounds);
    og::SimpleSetup ss(space);
    auto si = ss.getSpaceInformation();
    ss.setStateValidityChecker(std::make_shared<DiscChecker>(si, d));
    si->setMotionValidator(std::make_shared<SegmentValidator>(si, d));
    ob::ScopedState<> start(space), goal(space);
    start[0] = sx;
    start[1] = sy;
    goal[0] = gx;
    goal[1] = gy;
    ss.setStartAndGoalStates(start, goal, tol);
    if (planner == "rrtconnect")
      ss.setPlanner(std::make_shared<og::RRTConnect>(si));
    else
      ss.setPlanner(std::make_shared<og::RRTstar>(si));
    const auto t0 = std::chrono::steady_clock::now();
    ss.solve(ob::timedPlannerTerminationCondition(budget));
    const bool solved = ss.haveExactSolutionPath();
    if (solved && planner == "rrtconnect") ss.simplifySolution();
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << (solved ? 1 : 0) << ' ' << seconds;
    if (ss.haveSolutionPath()) {
      auto &path = ss.getSolutionPath();
      std::cout << ' ' << path.getStateCount();
      for (size_t i = 0; i < path.getStateCount(); ++i) {
        const double *p = xy(path.getState(i));
        std::cout << ' ' << p[0] << ' ' << p[1];
      }
    } else {
      std::cout << " 0";
    }
    std::cout << '\n';
  }
  std::cout.flush();
  return 0;
}
