// The compiled core of the whole-arm pair geometry and the safety decision's per-pair margins.
//
// One call per instant (the live step) or per block of instants (replay, the audit) does what the
// Python reference (coboguider/kinematics/distances.py, body_shapes.py, coboguider/monitor/decision.py,
// coboguider/core/field.py) does in many: Pinocchio's joint Jacobians and geometry placements, coal's
// distances and witness points (on the very GeometryModel and distance requests of the Python query,
// taken from its Python objects), the witness points' velocities, the directions link -> body
// (a capsule's segment point nearest to the witness; the overlap rules), and then per pair V_a, the
// speeds towards each other, d_ps (constant or ISO/TS 15066 S_p), d_ha, the margins, the deciding
// pair, its intensity, the ISO speed ratio and the slider's predicted ratio, and the same per worker.
// The live step (Core.live_step) also reads the samples' Python objects and runs the input checks
// itself, accepting only what coboguider/monitor/input_checks.py accepts (else the caller runs those
// checks, which say why): one call from the samples to the decision.
//
// Frames: the robot base frame (Pinocchio's world). Units: m, s, m/s, rad, rad/s.
// The Python path stays the reference: tests/test_compiled_core.py compares the two.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <boost/python.hpp>
#include <boost/version.hpp>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "pinocchio/multibody.hpp"
#include "pinocchio/geometry.hpp"
#include "pinocchio/algorithm/geometry.hpp"
#include "pinocchio/algorithm/jacobian.hpp"
#include "pinocchio/collision/distance.hpp"
#include "coal/config.hh"

namespace py = pybind11;
namespace bp = boost::python;
using Vec3 = Eigen::Vector3d;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

namespace {

constexpr double kInsideEps = 1e-6;        // distances.py _INSIDE_EPS_M
constexpr double kIso13855Near = 0.5;      // field.py ISO_13855_NEAR_M
constexpr double kInf = std::numeric_limits<double>::infinity();
// What Python may expect of this module's calls (compiled.CORE_INTERFACE): raised when a call's
// arguments or results change, so that a core built from an older source is refused, not misread.
// 2: step() returns every pair's d_ps; 3: set_safety() takes each body's t_r; 4: step() returns the slider's
// ratio and per-pair arrays (n_bodies, n_links), live_step() and set_inputs(); 5: Safety has the HPF's bounds
// on the body's acceleration; 6: level_filter_block(); 7: step() and live_step() take the joints' accelerations,
// Safety the bound on the robot's (the HPF's robot side); 8: the slider's prediction of a link passing the body
// (passing_share) and of a STOP no slider avoids (ratio 1), and the module's passing_share() and
// iso_allowed_ahead(); 9: passing_shares() (also the speed kept towards the body) for passing_share()
constexpr long kInterface = 9;

// A reference to the C++ object behind a Pinocchio Python object (boost.python).
template <typename T>
T &unwrap(const py::object &object, const char *what) {
  bp::object held{bp::handle<>(bp::borrowed(object.ptr()))};
  bp::extract<T &> extract(held);
  if (!extract.check()) throw std::invalid_argument(std::string("not a pinocchio ") + what);
  return extract();
}

// The safety parameters the decision reads (SafetyConfig and its IsoSeparation).
struct Safety {
  double k_r = 1.0, k_h = 1.0, psd_m = 0.25, d_hmax_m = 1.3, fixed_d_ha_m = 0.0;
  bool iso = false, has_fixed_d_ha = false, linear_stopping = true;
  double stale_limit_s = 0.05, human_speed = 2.0, human_speed_far = 1.6, robot_reaction_time_s = 0.1;
  double monitor_delay_s = 0.01, stopping_time_s = 0.3, stopping_distance_m = 0.1, intrusion_m = 0.0;
  double human_uncertainty_m = 0.01, robot_uncertainty_m = 0.001;
  // field.haptic_radius: the bounds on a moving and a resting body's acceleration, m/s^2, and what is moving, m/s
  double hand_accel = 0.0, hand_start_accel = 0.0, hand_speed_threshold = 0.1;
  // field.haptic_radius's robot side: the bound on a witness point's acceleration towards the body, m/s^2 (0: none)
  double robot_accel = 0.0;
  // the slider's prediction (monitor.Monitor with separation scaling; core/stopping.py slider_lead)
  bool slider_ahead = false;
  double slider_fixed_s = 0.1, stop_decel_rad_s2 = 4.0;
};

// The limits of the live step's input checks (monitor/input_checks.py, monitor/limits.py,
// monitor/time_alignment.py, kinematics/model_check.py), SI units.
struct Inputs {
  std::vector<std::string> body_names;
  std::vector<double> q_limit_rad, qd_limit_rad_s;                 // (6,): limits.joint_limits
  double body_position_sq_m2 = 25.0, body_speed_sq_m2_s2 = 100.0;  // limits.MAX_BODY_* squared
  double reach_m = 1.3, align_accel_rad_s2 = 40.0;                 // time_alignment.alignment_bound_m
  long tcp_joint = 6;                                              // model_check.ModelCheck
  std::vector<double> tcp_in_joint_m{0.0, 0.0, 0.0};
  double model_check_limit_m = 0.01;
};

// field.iso_separation_distance (before the extra uncertainty pair_limits adds), m.
double iso_separation(const Safety &s, double robot_toward, double body_toward) {
  const double v_body = std::max(body_toward, 0.0), v_r = std::max(robot_toward, 0.0);
  const double t_r = s.robot_reaction_time_s + s.stale_limit_s + s.monitor_delay_s;
  const double s_s = s.linear_stopping ? v_r * s.stopping_time_s / 2.0 : s.stopping_distance_m;
  const double rest = v_r * t_r + s_s + s.intrusion_m + s.human_uncertainty_m + s.robot_uncertainty_m;
  const double t_h = t_r + s.stopping_time_s;
  const double near = std::max(v_body, s.human_speed) * t_h + rest;
  const double far = std::max(std::max(v_body, s.human_speed_far) * t_h + rest, kIso13855Near);
  return near > kIso13855Near ? far : near;
}

// field._iso_linear and iso_human_time_s: S_p = per_speed v_r + human_time_s max(v_h, K) + rest.
struct IsoLinear {
  double per_speed, human_time_s, rest;
};

IsoLinear iso_linear(const Safety &s, double extra_m) {
  const double t_r = s.robot_reaction_time_s + s.stale_limit_s + s.monitor_delay_s;
  double per_speed, s_s;
  if (s.linear_stopping) {
    per_speed = t_r + s.stopping_time_s / 2.0;
    s_s = 0.0;
  } else {
    per_speed = t_r;
    s_s = s.stopping_distance_m;
  }
  return {per_speed, t_r + s.stopping_time_s,
          s_s + s.intrusion_m + s.human_uncertainty_m + s.robot_uncertainty_m + extra_m};
}

// field.iso_allowed_robot_speed, m/s.
double iso_allowed(const Safety &s, double distance, double body_toward, double extra_m) {
  const double v_body = std::max(body_toward, 0.0);
  const auto [per_speed, t_h, rest] = iso_linear(s, extra_m);
  const double near = (distance - std::max(v_body, s.human_speed) * t_h - rest) / per_speed;
  const double far = (distance - std::max(v_body, s.human_speed_far) * t_h - rest) / per_speed;
  return std::max(distance >= kIso13855Near ? far : near, 0.0);
}

// field.passing_shares: of a witness point moving across the direction at ``across`` (m/s) as well as towards the
// body's centre (at ``centre_distance``, m), the share of its straight-line approach it covers within ``window_s``
// (s) and the share of its speed towards the body left at the window's end.
std::pair<double, double> passing_shares(double distance, double centre_distance, double robot_toward, double across,
                                         double window_s) {
  if (!(distance > 0.0 && robot_toward > 0.0 && across > 0.0 && window_s > 0.0)) return {1.0, 1.0};
  const double rho = centre_distance, a = robot_toward, b = across;
  const double speed_2 = a * a + b * b;
  const double closest_s = a * rho / speed_2;
  const double s = std::min(window_s, closest_s);
  const double left = std::sqrt((rho - a * s) * (rho - a * s) + (b * s) * (b * s));
  if ((rho * b) * (rho * b) <= (rho - distance) * (rho - distance) * speed_2) return {1.0, 1.0};  // into the body
  const double covered = (2.0 * rho * a * s - speed_2 * s * s) / (rho + left);
  const double toward = closest_s > window_s ? (a * rho - speed_2 * window_s) / (a * left) : 0.0;
  return {std::min(std::max(covered / (a * window_s), 0.0), 1.0), std::min(std::max(toward, 0.0), 1.0)};
}

// field.iso_allowed_robot_speed_ahead, m/s: S_p solved in its near form within the separation predicted
// T_lead = fixed_s + ramp_s ahead (the robot at its speed for fixed_s, then ramping down), the robot covering
// ``share`` of its straight-line approach and keeping ``kept`` of its speed towards the body.
double iso_allowed_ahead(const Safety &s, double distance, double robot_toward, double body_toward, double extra_m,
                         double fixed_s, double ramp_s, double share, double kept) {
  const double v_body = std::max(body_toward, 0.0), v_r = std::max(robot_toward, 0.0);
  const double lead_s = fixed_s + ramp_s;
  const auto [per_speed, t_h, rest] = iso_linear(s, extra_m);
  double room = distance - std::max(v_body, s.human_speed) * t_h - rest;
  room = room - v_body * lead_s;
  const double grown = per_speed * kept;
  const double slack = std::max(room - share * v_r * (fixed_s + ramp_s / 2.0), 0.0);
  const double faster = room / (grown + lead_s * share);
  const double curve = v_r > 0.0 ? 2.0 * ramp_s * slack * share / v_r : 0.0;
  const double slower = slack > 0.0 ? 2.0 * slack / (grown + std::sqrt(grown * grown + curve)) : 0.0;
  return faster > v_r ? faster : slower;
}

// A new reference to attribute ``name`` of ``object``, or a null object (the error cleared).
py::object attribute(PyObject *object, const py::object &name) {
  PyObject *value = PyObject_GetAttr(object, name.ptr());
  if (value == nullptr) PyErr_Clear();
  return py::reinterpret_steal<py::object>(value);
}

// A Python float's value (floats and their subclasses only, as a sample's time).
bool read_float(const py::object &value, double &out) {
  if (!value || !PyFloat_Check(value.ptr())) return false;
  out = PyFloat_AS_DOUBLE(value.ptr());
  return true;
}

// Whether ``value`` is a Python object that is false (an error counts as true).
bool is_false(const py::object &value) { return value && PyObject_IsTrue(value.ptr()) == 0; }

// The n values of a 1-d float64 array of length ``n`` (at least n with ``at_least``) into ``out``.
bool read_vector(const py::object &value, long n, double *out, bool at_least = false) {
  if (!value || !py::array_t<double>::check_(value)) return false;
  const auto array = py::reinterpret_borrow<py::array>(value);
  if (array.ndim() != 1 || (at_least ? array.shape(0) < n : array.shape(0) != n)) return false;
  const char *data = static_cast<const char *>(array.data());
  const py::ssize_t stride = array.strides(0);
  for (long i = 0; i < n; ++i) out[i] = *reinterpret_cast<const double *>(data + i * stride);
  return true;
}

// The decision over some pairs (decision.decide, one instant): margins, deciding pair, its values.
struct Decided {
  double stop_margin = kInf, warn_margin = kInf;
  long pair = 0;
  double distance = 0.0, d_ps = 0.0, d_ha = 0.0, v_approach = 0.0, intensity = 0.0, speed_ratio = kInf;
  double slider_ratio = kInf;
};

class Core {
 public:
  Core(py::object model, py::object geom_model, py::object geom_data, long n_links, Array chain, Array radii,
       Array half_lengths, Array centroids)
      : model_obj_(model),
        geom_obj_(geom_model),
        model_(unwrap<pinocchio::Model>(model, "Model")),
        geom_(unwrap<pinocchio::GeometryModel>(geom_model, "GeometryModel")),
        data_(model_),
        check_data_(model_),
        gdata_(unwrap<pinocchio::GeometryData>(geom_data, "GeometryData")),
        n_links_(n_links),
        n_bodies_(radii.shape(0)),
        nv_(model_.nv) {
    n_pairs_ = n_links_ * n_bodies_;
    if (chain.ndim() != 2 || chain.shape(0) != nv_ || chain.shape(1) != n_links_)
      throw std::invalid_argument("chain must be (nv, n_links)");
    if (half_lengths.shape(0) != n_bodies_ || centroids.shape(0) != n_links_)
      throw std::invalid_argument("half_lengths (n_bodies,), centroids (n_links, 3)");
    if (static_cast<long>(geom_.geometryObjects.size()) != n_links_ + n_bodies_ ||
        static_cast<long>(geom_.collisionPairs.size()) != n_pairs_)
      throw std::invalid_argument("the geometry model must hold the links, then the bodies, and every pair");
    chain_.assign(chain.data(), chain.data() + nv_ * n_links_);
    radii_.assign(radii.data(), radii.data() + n_bodies_);
    half_.assign(half_lengths.data(), half_lengths.data() + n_bodies_);
    for (long l = 0; l < n_links_; ++l) centroids_.emplace_back(centroids.at(l, 0), centroids.at(l, 1), centroids.at(l, 2));
    for (double h : half_) capsules_ = capsules_ || h > 0.0;
    worker_of_body_.assign(n_bodies_, 0);
    pair_centre_.resize(n_pairs_);
    centres_.assign(3 * n_bodies_, 0.0);
    v_body_.assign(3 * n_bodies_, 0.0);
    rotations_.assign(9 * n_bodies_, 0.0);
  }

  long n_pairs() const { return n_pairs_; }

  // The safety parameters, each body's worker and each body's reaction time t_r (its worker's), s.
  void set_safety(const Safety &safety, std::vector<long> worker_of_body, std::vector<double> reaction_time_s) {
    if (static_cast<long>(worker_of_body.size()) != n_bodies_) throw std::invalid_argument("one worker per body");
    if (static_cast<long>(reaction_time_s.size()) != n_bodies_)
      throw std::invalid_argument("one reaction time per body");
    safety_ = safety;
    reaction_time_s_ = std::move(reaction_time_s);
    worker_of_body_ = std::move(worker_of_body);
    n_workers_ = 1 + *std::max_element(worker_of_body_.begin(), worker_of_body_.end());
  }

  // Geometry of one instant into caller buffers: distance (n_pairs), witness, direction, velocity (n_pairs, 3).
  void instant(const double *q, const double *qd, const double *centres, const double *rotations, double *distance,
               double *witness, double *direction, double *velocity) {
    pinocchio::computeJointJacobians(model_, data_, Eigen::Map<const Eigen::VectorXd>(q, nv_));
    pinocchio::updateGeometryPlacements(model_, data_, geom_, gdata_);
    for (long b = 0; b < n_bodies_; ++b) {
      pinocchio::SE3 &placement = gdata_.oMg[n_links_ + b];
      placement.translation() = Eigen::Map<const Vec3>(centres + 3 * b);
      if (half_[b] > 0.0) placement.rotation() = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rotations + 9 * b);
    }
    pinocchio::computeDistances(geom_, gdata_);
    bool overlap = false;
    for (long k = 0; k < n_pairs_; ++k) {
      const coal::DistanceResult &result = gdata_.distanceResults[k];
      distance[k] = result.min_distance;
      overlap = overlap || result.min_distance <= 0.0;
      Eigen::Map<Vec3>(witness + 3 * k) = result.nearest_points[0];
    }
    // Twists of the links (world frame, at the world origin): J's columns up to the link's joint, by qd.
    twists_.resize(n_links_);
    for (long l = 0; l < n_links_; ++l) {
      Eigen::Matrix<double, 6, 1> twist = Eigen::Matrix<double, 6, 1>::Zero();
      for (long j = 0; j < nv_; ++j) twist += data_.J.col(j) * (qd[j] * chain_[j * n_links_ + l]);
      twists_[l] = twist;
    }
    for (long k = 0; k < n_pairs_; ++k) {
      const long body = k / n_links_, link = k % n_links_;
      const Vec3 w = Eigen::Map<const Vec3>(witness + 3 * k);
      const Vec3 v = twists_[link].head<3>(), omega = twists_[link].tail<3>();
      Eigen::Map<Vec3>(velocity + 3 * k) = v + Vec3(omega[1] * w[2] - omega[2] * w[1], omega[2] * w[0] - omega[0] * w[2],
                                                    omega[0] * w[1] - omega[1] * w[0]);
      Vec3 centre = Eigen::Map<const Vec3>(centres + 3 * body);
      if (half_[body] > 0.0) {  // body_shapes.pair_centres: the segment's point nearest to the witness
        const Vec3 axis(rotations[9 * body + 2], rotations[9 * body + 5], rotations[9 * body + 8]);
        const Vec3 rel = w - centre;
        const double along = std::min(std::max(rel[0] * axis[0] + rel[1] * axis[1] + rel[2] * axis[2], -half_[body]), half_[body]);
        centre = centre + along * axis;
      }
      pair_centre_[k] = centre;
    }
    for (long k = 0; k < n_pairs_; ++k) {  // distances.WholeArmQuery._finish and _overlap_directions
      const long body = k / n_links_, link = k % n_links_;
      const Vec3 w = Eigen::Map<const Vec3>(witness + 3 * k);
      Vec3 offset = pair_centre_[k] - w;
      double norm;
      if (!overlap) {
        norm = distance[k] + radii_[body];
      } else {
        norm = std::sqrt(offset[0] * offset[0] + offset[1] * offset[1] + offset[2] * offset[2]);
        if (distance[k] <= 0.0 && (norm <= kInsideEps || distance[k] <= -radii_[body])) {
          const pinocchio::SE3 &placement = gdata_.oMg[link];
          const Vec3 centroid = placement.rotation() * centroids_[link] + placement.translation();
          const Vec3 away = offset + w - centroid;
          offset = away.dot(away) > kInsideEps * kInsideEps ? away : Vec3(0.0, 0.0, 1.0);
          norm = std::sqrt(offset.dot(offset));
        }
      }
      Eigen::Map<Vec3>(direction + 3 * k) = offset / norm;
    }
  }

  py::tuple geometry(Array q, Array qd, Array centres, py::object rotations) {
    check_instant(q, qd, centres);
    Array rot = rotations_of(rotations, {n_bodies_, 3, 3});
    Array distance(n_pairs_), witness({n_pairs_, 3L}), direction({n_pairs_, 3L}), velocity({n_pairs_, 3L});
    instant(q.data(), qd.data(), centres.data(), rot.size() ? rot.data() : nullptr, distance.mutable_data(),
            witness.mutable_data(), direction.mutable_data(), velocity.mutable_data());
    return py::make_tuple(distance, witness, direction, velocity);
  }

  py::tuple geometry_block(Array q, Array qd, Array centres, py::object rotations) {
    const long n = q.ndim() == 2 ? q.shape(0) : -1;
    if (n < 0 || q.shape(1) != nv_ || qd.ndim() != 2 || qd.shape(0) != n || qd.shape(1) != nv_ || centres.ndim() != 3 ||
        centres.shape(0) != n || centres.shape(1) != n_bodies_ || centres.shape(2) != 3)
      throw std::invalid_argument("q, qd (T, nv) and centres (T, n_bodies, 3)");
    Array rot = rotations_of(rotations, {n, n_bodies_, 3, 3});
    Array distance({n, n_pairs_}), witness({n, n_pairs_, 3L}), direction({n, n_pairs_, 3L}), velocity({n, n_pairs_, 3L});
    const double *pq = q.data(), *pqd = qd.data(), *pc = centres.data(), *pr = rot.size() ? rot.data() : nullptr;
    double *pd = distance.mutable_data(), *pw = witness.mutable_data(), *pn = direction.mutable_data(),
           *pv = velocity.mutable_data();
    {
      py::gil_scoped_release release;
      for (long i = 0; i < n; ++i)
        instant(pq + i * nv_, pqd + i * nv_, pc + i * 3 * n_bodies_, pr ? pr + i * 9 * n_bodies_ : nullptr,
                pd + i * n_pairs_, pw + i * 3 * n_pairs_, pn + i * 3 * n_pairs_, pv + i * 3 * n_pairs_);
    }
    return py::make_tuple(distance, witness, direction, velocity);
  }

  // The live step's geometry and decision at one instant, the samples as arrays that the caller checked
  // (monitor.Monitor.step after its input checks): see decide_step.
  // ``qdd``: the joints' accelerations, rad/s^2 (monitor/joint_accel.py; read only with Safety.robot_accel > 0).
  py::tuple step(Array q, Array qd, Array centres, py::object rotations, Array v_body, double extra_m, Array qdd) {
    check_instant(q, qd, centres);
    if (v_body.ndim() != 2 || v_body.shape(0) != n_bodies_ || v_body.shape(1) != 3)
      throw std::invalid_argument("v_body must be (n_bodies, 3)");
    check_qdd(qdd);
    Array rot = rotations_of(rotations, {n_bodies_, 3, 3});
    return decide_step(q.data(), qd.data(), centres.data(), rot.size() ? rot.data() : nullptr, v_body.data(), extra_m,
                       qdd.data());
  }

  // The whole live step from the samples' Python objects (monitor.Monitor.step): the input checks of
  // monitor/input_checks.py (the robot sample's age, shape, joint ranges, heartbeat guard and model
  // check; each body part's presence, age, streams, shape, range, optical tracking and a capsule's
  // orientation), the alignment of the joints to the newest body sample (time_alignment.py), then
  // decide_step. None wherever those checks could say anything but "usable" (or a value is not of the
  // plain type they are usually given, or an input is tracked by its IMU: the caller says so): the
  // caller then runs the Python checks, which give the reason or go on to ``step``. Else
  // (sample_times, *decide_step's values).
  py::object live_step(py::handle robot, py::handle bodies, double now, Array qdd) {
    if (!has_inputs_) throw std::invalid_argument("live_step needs set_inputs");
    check_qdd(qdd);
    const Inputs &in = inputs_;
    const double limit = safety_.stale_limit_s;
    double robot_t, q[kMaxDof], qd[kMaxDof], pose[3];
    if (robot.is_none()) return py::none();
    py::object robot_t_object = attribute(robot.ptr(), names_.t);
    if (!read_float(robot_t_object, robot_t)) return py::none();
    const double robot_age = now - robot_t;
    if (!(-limit <= robot_age && robot_age <= limit)) return py::none();
    if (!read_vector(attribute(robot.ptr(), names_.q), nv_, q) || !read_vector(attribute(robot.ptr(), names_.qd), nv_, qd))
      return py::none();
    for (long j = 0; j < nv_; ++j)
      if (!(std::fabs(q[j]) <= in.q_limit_rad[j] && std::fabs(qd[j]) <= in.qd_limit_rad_s[j])) return py::none();
    if (!is_false(attribute(robot.ptr(), names_.guard_tripped))) return py::none();
    const py::object tcp_pose = attribute(robot.ptr(), names_.tcp_pose);
    if (!tcp_pose) return py::none();
    if (!tcp_pose.is_none()) {  // ModelCheck.reason; near the limit its own computation decides
      if (!read_vector(tcp_pose, 3, pose, true)) return py::none();
      pinocchio::forwardKinematics(model_, check_data_, Eigen::Map<const Eigen::VectorXd>(q, nv_));
      const Vec3 gap = check_data_.oMi[in.tcp_joint].act(tcp_in_joint_) - Eigen::Map<const Vec3>(pose);
      if (!(std::sqrt(gap.dot(gap)) <= in.model_check_limit_m * (1.0 - 1e-9))) return py::none();
    }
    py::tuple times(n_bodies_ + 1);
    times[0] = std::move(robot_t_object);
    const bool dict = PyDict_CheckExact(bodies.ptr());
    double body_t = -kInf;
    for (long b = 0; b < n_bodies_; ++b) {
      py::object body;
      if (dict) {
        body = py::reinterpret_borrow<py::object>(PyDict_GetItemWithError(bodies.ptr(), names_.bodies[b].ptr()));
        if (!body) PyErr_Clear();
      } else {
        const py::object get = attribute(bodies.ptr(), names_.get);
        PyObject *found = get ? PyObject_CallOneArg(get.ptr(), names_.bodies[b].ptr()) : nullptr;
        if (get && found == nullptr) PyErr_Clear();
        body = py::reinterpret_steal<py::object>(found);
      }
      double t;
      if (!body || body.is_none()) return py::none();
      py::object t_object = attribute(body.ptr(), names_.t);
      if (!read_float(t_object, t)) return py::none();
      const double age = now - t;
      if (!(-limit <= age && age <= limit)) return py::none();
      if (!is_false(attribute(body.ptr(), names_.conflict))) return py::none();
      double *p = centres_.data() + 3 * b, *v = v_body_.data() + 3 * b;
      if (!read_vector(attribute(body.ptr(), names_.position), 3, p) ||
          !read_vector(attribute(body.ptr(), names_.velocity), 3, v))
        return py::none();
      if (!(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= in.body_position_sq_m2 &&
            v[0] * v[0] + v[1] * v[1] + v[2] * v[2] <= in.body_speed_sq_m2_s2))
        return py::none();
      const py::object optical = attribute(body.ptr(), names_.optical);
      if (!optical || PyObject_IsTrue(optical.ptr()) != 1) return py::none();
      if (half_[b] > 0.0) {  // quaternions.rotation_matrix, in its operations' order
        double x[4];
        if (!read_vector(attribute(body.ptr(), names_.orientation), 4, x)) return py::none();
        const double qx = x[0], qy = x[1], qz = x[2], qw = x[3];
        const double norm_2 = qx * qx + qy * qy + qz * qz + qw * qw;
        if (!std::isfinite(norm_2) || std::fabs(std::sqrt(norm_2) - 1.0) > in_quaternion_tolerance_) return py::none();
        const double f = 2.0 / norm_2;
        double *r = rotations_.data() + 9 * b;
        r[0] = 1 - f * (qy * qy + qz * qz), r[1] = f * (qx * qy - qz * qw), r[2] = f * (qx * qz + qy * qw);
        r[3] = f * (qx * qy + qz * qw), r[4] = 1 - f * (qx * qx + qz * qz), r[5] = f * (qy * qz - qx * qw);
        r[6] = f * (qx * qz - qy * qw), r[7] = f * (qy * qz + qx * qw), r[8] = 1 - f * (qx * qx + qy * qy);
      }
      if (b == 0 || t > body_t) body_t = t;  // Python's max: the first of equal values
      times[b + 1] = std::move(t_object);
    }
    // time_alignment.align_robot and alignment_bound_m
    const double dt = std::min(std::max(body_t - robot_t, -limit), limit);
    double aligned[kMaxDof];
    for (long j = 0; j < nv_; ++j) aligned[j] = q[j] + qd[j] * dt;
    const double extra_m = safety_.iso ? 6 * 0.5 * in.align_accel_rad_s2 * dt * dt * in.reach_m : 0.0;
    py::tuple decided = decide_step(aligned, qd, centres_.data(), capsules_ ? rotations_.data() : nullptr,
                                    v_body_.data(), extra_m, qdd.data());
    py::tuple out(decided.size() + 1);
    out[0] = std::move(times);
    for (size_t i = 0; i < decided.size(); ++i) out[i + 1] = decided[i];
    return std::move(out);
  }

  void set_inputs(const Inputs &inputs, double quaternion_tolerance) {
    if (static_cast<long>(inputs.body_names.size()) != n_bodies_ || static_cast<long>(inputs.q_limit_rad.size()) != nv_ ||
        static_cast<long>(inputs.qd_limit_rad_s.size()) != nv_ || inputs.tcp_in_joint_m.size() != 3 ||
        inputs.tcp_joint < 0 || inputs.tcp_joint >= model_.njoints || nv_ > kMaxDof)
      throw std::invalid_argument("inputs: one name per body, (nv,) joint limits, a joint and a point (3,)");
    inputs_ = inputs;
    in_quaternion_tolerance_ = quaternion_tolerance;
    tcp_in_joint_ = Vec3(inputs.tcp_in_joint_m[0], inputs.tcp_in_joint_m[1], inputs.tcp_in_joint_m[2]);
    names_.bodies.clear();
    for (const std::string &name : inputs.body_names) names_.bodies.push_back(interned(name.c_str()));
    has_inputs_ = true;
  }

 private:
  static constexpr long kMaxDof = 16;

  static py::object interned(const char *text) { return py::reinterpret_steal<py::object>(PyUnicode_InternFromString(text)); }

  // The geometry and decision at one instant (decision.pair_approach, pair_limits, decide, speed_ratio
  // and, with the slider's prediction, its lead as core/stopping.slider_lead; the per-worker decisions
  // of Monitor._worker_decisions): (distance, direction, v_approach, d_ps, d_ha, the 10 values of
  // monitor.Decided, the workers' (stop margin, warn margin, pair, intensity)); per-pair arrays
  // (n_bodies, n_links), the directions (n_pairs, 3). ``q`` aligned to the bodies' time, ``qd`` the sample's.
  py::tuple decide_step(const double *q, const double *qd, const double *centres, const double *rot,
                        const double *vb, double extra_m, const double *qdd) {
    Array distance({n_bodies_, n_links_}), direction({n_pairs_, 3L}), v_approach({n_bodies_, n_links_}),
        d_ps({n_bodies_, n_links_}), d_ha({n_bodies_, n_links_});
    witness_.resize(3 * n_pairs_);
    velocity_.resize(3 * n_pairs_);
    d_ps_.resize(n_pairs_);
    ratio_.resize(n_pairs_);
    ahead_.resize(n_pairs_);
    double *pd = distance.mutable_data(), *pn = direction.mutable_data(), *pa = v_approach.mutable_data(),
           *ph = d_ha.mutable_data();
    instant(q, qd, centres, rot, pd, witness_.data(), pn, velocity_.data());
    const Safety &s = safety_;
    double ramp_s = 0.0;  // stopping.slider_lead: the leading joint's speed over the slider's deceleration
    if (s.slider_ahead) {
      double lead_rad_s = 0.0;
      for (long j = 0; j < nv_; ++j) lead_rad_s = j == 0 ? std::fabs(qd[j]) : std::max(lead_rad_s, std::fabs(qd[j]));
      ramp_s = lead_rad_s / s.stop_decel_rad_s2;
    }
    // field.iso_human_time_s: the PSD's growth with the body's speed ("iso"), s
    const double growth_s =
        s.iso ? s.robot_reaction_time_s + s.stale_limit_s + s.monitor_delay_s + s.stopping_time_s : 0.0;
    // field.iso_robot_time_s: ... with the robot's ("iso"), s
    const double robot_growth_s = s.iso ? iso_linear(s, 0.0).per_speed : 0.0;
    if (s.robot_accel > 0.0) {  // distances.WholeArmQuery.witness_acceleration: J(q) qdd, the links' twists by qdd
      accel_twists_.resize(n_links_);
      for (long l = 0; l < n_links_; ++l) {
        Eigen::Matrix<double, 6, 1> twist = Eigen::Matrix<double, 6, 1>::Zero();
        for (long j = 0; j < nv_; ++j) twist += data_.J.col(j) * (qdd[j] * chain_[j * n_links_ + l]);
        accel_twists_[l] = twist;
      }
    }
    for (long k = 0; k < n_pairs_; ++k) {
      const long body = k / n_links_;
      const double *n = pn + 3 * k, *vr = velocity_.data() + 3 * k, *vh = vb + 3 * body;
      const double va = (s.k_r * vr[0] - s.k_h * vh[0]) * n[0] + (s.k_r * vr[1] - s.k_h * vh[1]) * n[1] +
                        (s.k_r * vr[2] - s.k_h * vh[2]) * n[2];
      pa[k] = va;
      double d_ps = s.psd_m, toward = va;  // toward: the body's own speed towards the link ("iso"), else V_a
      ratio_[k] = ahead_[k] = kInf;
      if (s.iso) {
        const double robot_toward = vr[0] * n[0] + vr[1] * n[1] + vr[2] * n[2];
        const double body_toward = -(vh[0] * n[0] + vh[1] * n[1] + vh[2] * n[2]);
        toward = body_toward;
        d_ps = iso_separation(s, robot_toward, body_toward) + extra_m;
        if (robot_toward > 0.0) {
          ratio_[k] = iso_allowed(s, pd[k], body_toward, extra_m) / robot_toward;
          if (s.slider_ahead) {  // decision.pair_approach's speed across and centre distance, pair_speed_ratios
            const double rel[3] = {vr[0] - vh[0], vr[1] - vh[1], vr[2] - vh[2]};
            const double along = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2];
            const double perp[3] = {rel[0] - along * n[0], rel[1] - along * n[1], rel[2] - along * n[2]};
            const double across = std::sqrt(perp[0] * perp[0] + perp[1] * perp[1] + perp[2] * perp[2]);
            const auto [share, kept] = passing_shares(pd[k], pd[k] + radii_[body], robot_toward, across,
                                                      s.slider_fixed_s + ramp_s / 2.0);
            const double allowed = iso_allowed_ahead(s, pd[k], robot_toward, body_toward, extra_m, s.slider_fixed_s,
                                                     ramp_s, share, kept);
            ahead_[k] = allowed > 0.0 ? allowed / robot_toward : 1.0;  // 0: a STOP is coming, the speed is kept
          }
        }
      }
      d_ps_[k] = d_ps;
      const double t_r = reaction_time_s_[body];
      double r_h = std::max(va, 0.0) * t_r;  // field.haptic_radius
      if (s.hand_accel > 0.0 || s.hand_start_accel > 0.0) {
        const double accel = toward > s.hand_speed_threshold ? s.hand_accel : s.hand_start_accel;
        r_h = r_h + accel * t_r * (t_r / 2.0 + growth_s);
      }
      if (s.robot_accel > 0.0) {  // field.robot_approach_accel and haptic_radius's robot side
        const long link = k % n_links_;
        const Vec3 w(witness_[3 * k], witness_[3 * k + 1], witness_[3 * k + 2]);
        const Vec3 a = accel_twists_[link].head<3>(), alpha = accel_twists_[link].tail<3>();
        const Vec3 acc = a + Vec3(alpha[1] * w[2] - alpha[2] * w[1], alpha[2] * w[0] - alpha[0] * w[2],
                                  alpha[0] * w[1] - alpha[1] * w[0]);
        const double ahead = acc[0] * n[0] + acc[1] * n[1] + acc[2] * n[2];
        const double taken = std::isnan(ahead) ? s.robot_accel : std::min(std::max(ahead, 0.0), s.robot_accel);
        if (taken != 0.0) r_h = r_h + taken * t_r * (t_r / 2.0 + robot_growth_s);
      }
      ph[k] = s.has_fixed_d_ha ? std::max(s.fixed_d_ha_m, d_ps) + 0.0 * va : std::min(s.d_hmax_m, d_ps + r_h);
    }
    std::copy(d_ps_.begin(), d_ps_.end(), d_ps.mutable_data());
    const Decided all = decide(pd, pa, ph, -1);
    py::tuple workers;
    if (n_workers_ > 1) {
      workers = py::tuple(n_workers_);
      for (long w = 0; w < n_workers_; ++w) {
        const Decided one = decide(pd, pa, ph, w);
        workers[w] = py::make_tuple(one.stop_margin, one.warn_margin, one.pair, one.intensity);
      }
    }
    return py::make_tuple(distance, direction, v_approach, d_ps, d_ha, all.stop_margin, all.warn_margin, all.pair,
                          all.distance, all.d_ps, all.d_ha, all.v_approach, all.intensity, all.speed_ratio,
                          all.slider_ratio, workers);
  }

  // decision.decide over the pairs of worker ``worker`` (every pair when < 0).
  Decided decide(const double *distance, const double *v_approach, const double *d_ha, long worker) const {
    Decided r;
    long stop_pair = -1, warn_pair = -1;
    for (long k = 0; k < n_pairs_; ++k) {
      if (worker >= 0 && worker_of_body_[k / n_links_] != worker) continue;
      const double stop = distance[k] - d_ps_[k], warn = distance[k] - d_ha[k];
      if (stop_pair < 0 || stop < r.stop_margin) r.stop_margin = stop, stop_pair = k;
      if (warn_pair < 0 || warn < r.warn_margin) r.warn_margin = warn, warn_pair = k;
      r.speed_ratio = std::min(r.speed_ratio, ratio_[k]);
      if (worker < 0) r.slider_ratio = std::min(r.slider_ratio, ahead_[k]);
    }
    r.pair = r.stop_margin < 0.0 ? stop_pair : warn_pair;
    r.distance = distance[r.pair];
    r.d_ps = d_ps_[r.pair];
    r.d_ha = d_ha[r.pair];
    r.v_approach = v_approach[r.pair];
    const double span = r.d_ha - r.d_ps, depth = r.d_ha - r.distance;  // field.haptic_intensity
    r.intensity = std::min(std::max(depth / std::max(span, 1e-9), 0.0), 1.0);
    return r;
  }

  void check_qdd(const Array &qdd) const {
    if (qdd.ndim() != 1 || qdd.shape(0) != nv_) throw std::invalid_argument("qdd must be (nv,)");
  }

  void check_instant(const Array &q, const Array &qd, const Array &centres) const {
    if (q.ndim() != 1 || q.shape(0) != nv_ || qd.ndim() != 1 || qd.shape(0) != nv_ || centres.ndim() != 2 ||
        centres.shape(0) != n_bodies_ || centres.shape(1) != 3)
      throw std::invalid_argument("q, qd (nv,) and centres (n_bodies, 3)");
  }

  Array rotations_of(const py::object &rotations, std::vector<py::ssize_t> shape) const {
    if (rotations.is_none()) {
      if (capsules_) throw std::invalid_argument("a capsule body part needs its orientation (rotations)");
      return Array(0);
    }
    Array rot = Array::ensure(rotations);
    if (!rot || rot.ndim() != static_cast<py::ssize_t>(shape.size()))
      throw std::invalid_argument("rotations have the wrong shape");
    for (size_t i = 0; i < shape.size(); ++i)
      if (rot.shape(i) != shape[i]) throw std::invalid_argument("rotations have the wrong shape");
    return rot;
  }

  py::object model_obj_, geom_obj_;  // keep the Python objects (and so the C++ ones) alive
  const pinocchio::Model &model_;
  const pinocchio::GeometryModel &geom_;
  pinocchio::Data data_;
  pinocchio::GeometryData gdata_;  // a copy of the Python query's: the same distance requests
  long n_links_, n_bodies_, nv_, n_pairs_ = 0, n_workers_ = 1;
  bool capsules_ = false;
  std::vector<double> chain_, radii_, half_, witness_, velocity_, d_ps_, ratio_, ahead_;
  std::vector<double> centres_, v_body_, rotations_;  // live_step's copies of the samples
  pinocchio::Data check_data_;                        // live_step's model check (its own kinematics)
  Inputs inputs_;
  bool has_inputs_ = false;
  double in_quaternion_tolerance_ = 0.1;
  Vec3 tcp_in_joint_ = Vec3::Zero();
  struct Names {  // interned attribute names and the body parts' names
    py::object t = interned("t"), q = interned("q"), qd = interned("qd"), tcp_pose = interned("tcp_pose"),
               guard_tripped = interned("guard_tripped"), position = interned("position"),
               velocity = interned("velocity"), orientation = interned("orientation"), optical = interned("optical"),
               conflict = interned("conflict"), get = interned("get");
    std::vector<py::object> bodies;
  } names_;
  std::vector<Vec3> centroids_, pair_centre_;  // centroids_: each link's, in its shape's frame (placed by oMg)
  std::vector<Eigen::Matrix<double, 6, 1>> twists_, accel_twists_;
  std::vector<long> worker_of_body_;
  std::vector<double> reaction_time_s_;
  Safety safety_;
};

// The level filter over a block of samples (coboguider/monitor/level_filter.py LevelFilter.update,
// and force_stop at a sample whose input is missing), sample by sample: the same comparisons in the
// same double arithmetic, so the same levels and reasons. Levels as core/state.py Level (0 CLEAR,
// 1 WARN, 2 STOP). The reasons come back as codes (FilterReason) and a reference each: the deciding
// pair (the value of pair[i]) for the ones naming a pair, the sample's index for a missing input's;
// Python turns them into its Reason objects. The filter's state (level, release pending and its
// start time in s, raised by proximity) goes in and comes back out.
enum FilterReason : int8_t {
  kReasonCarried = 0,    // the reason the filter had before the block
  kReasonMissing = 1,    // the missing input's reason of sample ref
  kReasonClear = 2,      // CLEAR
  kReasonInsidePsd = 3,  // proximity: body inside link PSD
  kReasonInsideHpf = 4,  // proximity: body inside link HPF
  kReasonBand = 5,       // hold: body within the hysteresis band of link HPF
  kReasonHeld = 6,       // hold: held LEVEL: body left link PSD/HPF (the zone of the sample's level)
};

using Flags = py::array_t<bool, py::array::c_style | py::array::forcecast>;
using Indices = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

py::tuple level_filter_block(Array t, Array stop_margin, Array warn_margin, Flags missing, Indices pair, int level,
                             bool releasing, double since, bool by_proximity, double hysteresis_m, double hold_s) {
  const py::ssize_t n = t.size();
  if (stop_margin.size() != n || warn_margin.size() != n || missing.size() != n || pair.size() != n)
    throw std::invalid_argument("t, stop_margin, warn_margin, missing and pair must have one entry per sample");
  if (level < 0 || level > 2) throw std::invalid_argument("level must be 0, 1 or 2");
  py::array_t<int8_t> levels(n), codes(n);
  py::array_t<int64_t> refs(n);
  const double *tp = t.data(), *sp = stop_margin.data(), *wp = warn_margin.data();
  const bool *mp = missing.data();
  const int64_t *pp = pair.data();
  int8_t *lo = levels.mutable_data(), *co = codes.mutable_data();
  int64_t *ro = refs.mutable_data();
  int8_t code = kReasonCarried;
  int64_t ref = 0;
  for (py::ssize_t i = 0; i < n; ++i) {
    if (mp[i]) {  // force_stop
      releasing = false;
      by_proximity = false;
      level = 2;
      code = kReasonMissing;
      ref = i;
    } else {
      const double stop = sp[i], warn = wp[i];
      const int raw = stop < 0.0 ? 2 : warn < 0.0 ? 1 : 0;
      if (raw >= level) {
        releasing = false;
        level = raw;
        if (raw != 0) {
          code = raw == 2 ? kReasonInsidePsd : kReasonInsideHpf;
          ref = pp[i];
          by_proximity = true;
        } else {
          code = kReasonClear;
        }
      } else {
        const int held = stop < hysteresis_m ? 2 : warn < hysteresis_m ? 1 : 0;
        bool released = false;
        if (held >= level) {
          releasing = false;
        } else if (!releasing) {
          releasing = true;
          since = tp[i];
        } else if (tp[i] - since >= hold_s) {
          releasing = false;
          released = true;
          level = held;
          if (held == 0) {
            code = kReasonClear;
          } else {
            code = warn < 0.0 ? kReasonInsideHpf : kReasonBand;
            ref = pp[i];
          }
        }
        if (!released && by_proximity) {
          code = kReasonHeld;
          ref = pp[i];
        }
      }
    }
    lo[i] = static_cast<int8_t>(level);
    co[i] = code;
    ro[i] = ref;
  }
  return py::make_tuple(levels, codes, refs, level, releasing, since, by_proximity);
}

}  // namespace

PYBIND11_MODULE(pair_core, m) {
  m.doc() = "The compiled core of the whole-arm pair geometry and decision (see coboguider.kinematics.compiled).";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  m.attr("COAL_VERSION") = COAL_VERSION;
  m.attr("INTERFACE") = kInterface;
  m.attr("BOOST_VERSION") = BOOST_LIB_VERSION;
  m.attr("EIGEN_VERSION") = std::to_string(EIGEN_WORLD_VERSION) + "." + std::to_string(EIGEN_MAJOR_VERSION) + "." +
                            std::to_string(EIGEN_MINOR_VERSION);
  py::class_<Safety>(m, "Safety")
      .def(py::init<>())
      .def_readwrite("k_r", &Safety::k_r)
      .def_readwrite("k_h", &Safety::k_h)
      .def_readwrite("psd_m", &Safety::psd_m)
      .def_readwrite("d_hmax_m", &Safety::d_hmax_m)
      .def_readwrite("fixed_d_ha_m", &Safety::fixed_d_ha_m)
      .def_readwrite("has_fixed_d_ha", &Safety::has_fixed_d_ha)
      .def_readwrite("iso", &Safety::iso)
      .def_readwrite("linear_stopping", &Safety::linear_stopping)
      .def_readwrite("stale_limit_s", &Safety::stale_limit_s)
      .def_readwrite("human_speed", &Safety::human_speed)
      .def_readwrite("human_speed_far", &Safety::human_speed_far)
      .def_readwrite("robot_reaction_time_s", &Safety::robot_reaction_time_s)
      .def_readwrite("hand_accel", &Safety::hand_accel)
      .def_readwrite("hand_start_accel", &Safety::hand_start_accel)
      .def_readwrite("hand_speed_threshold", &Safety::hand_speed_threshold)
      .def_readwrite("robot_accel", &Safety::robot_accel)
      .def_readwrite("monitor_delay_s", &Safety::monitor_delay_s)
      .def_readwrite("stopping_time_s", &Safety::stopping_time_s)
      .def_readwrite("stopping_distance_m", &Safety::stopping_distance_m)
      .def_readwrite("intrusion_m", &Safety::intrusion_m)
      .def_readwrite("human_uncertainty_m", &Safety::human_uncertainty_m)
      .def_readwrite("robot_uncertainty_m", &Safety::robot_uncertainty_m)
      .def_readwrite("slider_ahead", &Safety::slider_ahead)
      .def_readwrite("slider_fixed_s", &Safety::slider_fixed_s)
      .def_readwrite("stop_decel_rad_s2", &Safety::stop_decel_rad_s2);
  m.def("passing_shares", &passing_shares, "field.passing_shares for one pair (m, m/s, s)");
  m.def("iso_allowed_ahead", &iso_allowed_ahead,
        "field.iso_allowed_robot_speed_ahead for one pair (Safety, distance, robot and body speeds towards each other, "
        "extra uncertainty, fixed_s, ramp_s, covered share, share of the speed kept; m, m/s, s)");
  py::class_<Inputs>(m, "Inputs")
      .def(py::init<>())
      .def_readwrite("body_names", &Inputs::body_names)
      .def_readwrite("q_limit_rad", &Inputs::q_limit_rad)
      .def_readwrite("qd_limit_rad_s", &Inputs::qd_limit_rad_s)
      .def_readwrite("body_position_sq_m2", &Inputs::body_position_sq_m2)
      .def_readwrite("body_speed_sq_m2_s2", &Inputs::body_speed_sq_m2_s2)
      .def_readwrite("reach_m", &Inputs::reach_m)
      .def_readwrite("align_accel_rad_s2", &Inputs::align_accel_rad_s2)
      .def_readwrite("tcp_joint", &Inputs::tcp_joint)
      .def_readwrite("tcp_in_joint_m", &Inputs::tcp_in_joint_m)
      .def_readwrite("model_check_limit_m", &Inputs::model_check_limit_m);
  py::class_<Core>(m, "Core")
      .def(py::init<py::object, py::object, py::object, long, Array, Array, Array, Array>())
      .def_property_readonly("n_pairs", &Core::n_pairs)
      .def("set_safety", &Core::set_safety)
      .def("geometry", &Core::geometry)
      .def("geometry_block", &Core::geometry_block)
      .def("step", &Core::step)
      .def("set_inputs", &Core::set_inputs)
      .def("live_step", &Core::live_step);
  m.def("level_filter_block", &level_filter_block, "The level filter over a block of samples (see its comment).");
}
