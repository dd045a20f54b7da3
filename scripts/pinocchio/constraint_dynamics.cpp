// Pinocchio's side of the benchmark against coopsim (scripts/bench-pinocchio.sh, issue 11).
// Bench-only: built against the headers of the `pin`/`libpinocchio` wheels, never a
// dependency of the project.
//
// The system is the one coopsim simulates, read from the file that
// `pinocchio_pair export PRESET FILE` writes (wasm-sim/examples/pinocchio_pair.rs): two arms
// of revolute joints (each about its own z axis, Pinocchio's JointModelRZ) and the held box
// as a free-flyer, tied together by two 6D contact constraints (RigidConstraintModel
// CONTACT_6D, LOCAL frame) between each arm's tool frame and the box's grasp frame. One
// evaluation is `constraintDynamics` (forward pass with FK and velocities, CRBA, bias by
// RNEA, the sparse Cholesky of the KKT system, contact forces) plus `integrate` of the state
// (semi-implicit Euler, the free-flyer on SE(3)).
//
//   constraint_dynamics check SYSTEM                  physics check against coopsim's solution
//   constraint_dynamics time SYSTEM BATCHES BATCH     median ns of one evaluation
//   constraint_dynamics count SYSTEM N                N evaluations (for callgrind)

#if __has_include(<pinocchio/multibody.hpp>) // Pinocchio 4
  #include <pinocchio/multibody.hpp>
#else // Pinocchio 3 (PIN_VERSION=3.9.0)
  #include <pinocchio/multibody/data.hpp>
  #include <pinocchio/multibody/model.hpp>
#endif
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace pin = pinocchio;
using Eigen::Matrix3d;
using Eigen::Vector3d;
using Eigen::VectorXd;

// The file: one quantity a line, a label and its numbers; repeated labels in order.
struct SystemFile
{
  std::map<std::string, std::vector<std::vector<double>>> values;
  std::map<std::string, size_t> cursor;

  explicit SystemFile(const std::string & path)
  {
    std::ifstream in(path);
    if (!in)
      throw std::runtime_error("cannot read " + path);
    std::string line;
    while (std::getline(in, line))
    {
      std::istringstream s(line);
      std::string label;
      if (!(s >> label))
        continue;
      std::vector<double> v;
      double x;
      while (s >> x)
        v.push_back(x);
      values[label].push_back(v);
    }
  }

  // The next line with this label.
  const std::vector<double> & next(const std::string & label)
  {
    auto it = values.find(label);
    size_t & k = cursor[label];
    if (it == values.end() || k >= it->second.size())
      throw std::runtime_error("missing " + label);
    return it->second[k++];
  }

  VectorXd vec(const std::string & label)
  {
    const auto & v = next(label);
    return Eigen::Map<const VectorXd>(v.data(), (Eigen::Index)v.size());
  }

  static Matrix3d mat(const double * p)
  {
    Matrix3d m;
    m << p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8];
    return m;
  }

  pin::SE3 frame(const std::string & label)
  {
    const auto & v = next(label);
    return pin::SE3(mat(v.data() + 3), Vector3d(v[0], v[1], v[2]));
  }
};

struct System
{
  pin::Model model;
  std::vector<pin::RigidConstraintModel> contacts;
  VectorXd q, v, tau; // Pinocchio's: arms' joints, then the box's free-flyer
  double baumgarte_rate = 0.0;
  // coopsim's state and solution (world axes).
  int nt = 0;
  VectorXd expected_qdd, expected_object_accel, expected_h;
  pin::SE3 tool_pose[2];
};

System build(const std::string & path)
{
  SystemFile f(path);
  System s;
  pin::Model & m = s.model;
  VectorXd g = f.vec("gravity");
  m.gravity.linear(g.head<3>());
  s.baumgarte_rate = f.vec("baumgarte_rate")[0];
  const double object_mass = f.vec("object_mass")[0];
  const Matrix3d object_inertia = SystemFile::mat(f.next("object_inertia").data());
  pin::SE3 grasp[2] = {f.frame("grasp"), f.frame("grasp")};
  pin::JointIndex tip[2];
  pin::SE3 tool[2];
  std::vector<double> friction;
  for (int i = 0; i < 2; ++i)
  {
    const int n = (int)f.vec("arm")[0];
    pin::JointIndex parent = 0;
    for (int j = 0; j < n; ++j)
    {
      const pin::SE3 placement = f.frame("joint_placement");
      const pin::SE3 body = f.frame("body_placement");
      const auto & b = f.next("body_inertia");
      const std::string name = "arm" + std::to_string(i + 1) + "_joint" + std::to_string(j + 1);
      parent = m.addJoint(parent, pin::JointModelRZ(), placement, name);
      // Mass, centre of mass and inertia about it, in the body frame.
      const pin::Inertia inertia(b[0], Vector3d(b[1], b[2], b[3]), SystemFile::mat(b.data() + 4));
      m.appendBodyToJoint(parent, inertia, body);
      friction.push_back(f.vec("friction")[0]);
    }
    tip[i] = parent;
    tool[i] = f.frame("tool");
  }
  const pin::JointIndex box = m.addJoint(0, pin::JointModelFreeFlyer(), pin::SE3::Identity(), "box");
  m.appendBodyToJoint(box, pin::Inertia(object_mass, Vector3d::Zero(), object_inertia));

  for (int i = 0; i < 2; ++i)
  {
    pin::RigidConstraintModel c(pin::CONTACT_6D, m, tip[i], tool[i], box, grasp[i], pin::LOCAL);
    c.name = "grasp" + std::to_string(i + 1);
    s.contacts.push_back(c);
  }

  s.nt = (int)friction.size();
  const VectorXd q = f.vec("q"), qd = f.vec("qd"), tau = f.vec("tau");
  const pin::SE3 object = f.frame("object_pose");
  const VectorXd twist = f.vec("object_twist"); // [p_o dot; omega], world axes
  f.vec("drift");
  s.tool_pose[0] = f.frame("tool_pose");
  s.tool_pose[1] = f.frame("tool_pose");
  s.expected_qdd = f.vec("expected_qdd");
  s.expected_object_accel = f.vec("expected_object_accel");
  s.expected_h = f.vec("expected_h");

  s.q.resize(m.nq);
  s.v.resize(m.nv);
  s.tau = VectorXd::Zero(m.nv);
  s.q.head(s.nt) = q;
  s.v.head(s.nt) = qd;
  for (int k = 0; k < s.nt; ++k)
    s.tau[k] = tau[k] - friction[k] * qd[k]; // coopsim's viscous friction as a torque
  const Eigen::Quaterniond quat(object.rotation());
  s.q.segment<3>(s.nt) = object.translation();
  s.q.segment<4>(s.nt + 3) = quat.coeffs(); // x, y, z, w
  // The free-flyer's velocity is the body twist in the body frame.
  const Matrix3d rt = object.rotation().transpose();
  s.v.segment<3>(s.nt) = rt * twist.head<3>();
  s.v.segment<3>(s.nt + 3) = rt * twist.tail<3>();
  return s;
}

void set_baumgarte(System & s, double rate)
{
  for (auto & c : s.contacts)
  {
#if PINOCCHIO_VERSION_AT_LEAST(4, 0, 0)
    c.baumgarte_corrector_parameters().Kp = rate * rate;
    c.baumgarte_corrector_parameters().Kd = 2.0 * rate;
#else
    c.corrector.Kp.setConstant(rate * rate);
    c.corrector.Kd.setConstant(2.0 * rate);
#endif
  }
}

void init_constraint_dynamics(
  System & s, pin::Data & data, std::vector<pin::RigidConstraintData> & cdata)
{
#if PINOCCHIO_VERSION_AT_LEAST(4, 0, 0)
  pin::initConstraintDynamics(s.model, data, s.contacts, cdata);
#else
  (void)cdata;
  pin::initConstraintDynamics(s.model, data, s.contacts);
#endif
}

static double max_abs(const VectorXd & v)
{
  return v.cwiseAbs().maxCoeff();
}

int check(System & s)
{
  set_baumgarte(s, 0.0);
  pin::Data data(s.model);
  std::vector<pin::RigidConstraintData> cdata;
  for (const auto & c : s.contacts)
    cdata.push_back(pin::RigidConstraintData(c));
  init_constraint_dynamics(s, data, cdata);
  pin::ProximalSettings settings;
  const VectorXd a = pin::constraintDynamics(s.model, data, s.q, s.v, s.tau, s.contacts, cdata, settings);

  const int nt = s.nt;
  // Joint accelerations.
  const VectorXd dq = a.head(nt) - s.expected_qdd;
  // Box: Pinocchio's ddq of the free-flyer is the derivative of the body-frame twist; the
  // classical acceleration of its origin in world axes is R (a_lin + w x v).
  const pin::SE3 & oMb = data.oMi[s.model.njoints - 1];
  const Vector3d vl = s.v.segment<3>(nt), wl = s.v.segment<3>(nt + 3);
  Eigen::Matrix<double, 6, 1> box;
  box.head<3>() = oMb.rotation() * (a.segment<3>(nt) + wl.cross(vl));
  box.tail<3>() = oMb.rotation() * a.segment<3>(nt + 3);
  const VectorXd dbox = box - s.expected_object_accel;
  // Contact wrenches: Pinocchio's contact_force acts on joint 1's body (the arm) at the
  // contact frame, in its axes; coopsim's h_i is what arm i applies ON the object at its
  // tool origin in world axes, so h_i = -R_tool f.
  Eigen::Matrix<double, 12, 1> h;
  for (int i = 0; i < 2; ++i)
  {
    const Matrix3d r = cdata[i].oMc1.rotation();
    h.segment<3>(6 * i) = -r * cdata[i].contact_force.linear();
    h.segment<3>(6 * i + 3) = -r * cdata[i].contact_force.angular();
  }
  const VectorXd dh = h - s.expected_h;
  // The tool frames (forward kinematics).
  double dpose = 0.0;
  for (int i = 0; i < 2; ++i)
  {
    dpose = std::max(dpose, (cdata[i].oMc1.translation() - s.tool_pose[i].translation()).cwiseAbs().maxCoeff());
    dpose = std::max(dpose, (cdata[i].oMc1.rotation() - s.tool_pose[i].rotation()).cwiseAbs().maxCoeff());
  }
  std::printf("physics check (same q, qd, tau, gravity; Baumgarte off in both):\n");
  std::printf("  tool frames (FK):           max |diff| %.3e  (m / rotation entries)\n", dpose);
  std::printf("  joint accelerations (12):   max |diff| %.3e rad/s^2, max |qdd| %.3e\n", max_abs(dq), max_abs(s.expected_qdd));
  std::printf("  box acceleration (6):       max |diff| %.3e, max |value| %.3e\n", max_abs(dbox), max_abs(s.expected_object_accel));
  std::printf("  contact wrenches h (12):    max |diff| %.3e N|N m, max |h| %.3e\n", max_abs(dh), max_abs(s.expected_h));
  std::printf("  qdd pinocchio:");
  for (int k = 0; k < nt; ++k)
    std::printf(" %.12g", a[k]);
  std::printf("\n  qdd coopsim:  ");
  for (int k = 0; k < nt; ++k)
    std::printf(" %.12g", s.expected_qdd[k]);
  std::printf("\n");
  const double rel = std::max({max_abs(dq) / max_abs(s.expected_qdd), max_abs(dbox) / max_abs(s.expected_object_accel),
                               max_abs(dh) / max_abs(s.expected_h)});
  std::printf("  largest relative difference: %.3e\n", rel);
  return rel < 1e-8 ? 0 : 1;
}

// One evaluation: constraintDynamics at the state, then a semi-implicit Euler step of it
// (v + dt a, then integrate q on the configuration manifold). The state itself is not
// advanced, so every repetition does the same work at the same moving state.
struct Bench
{
  System & s;
  pin::Data data;
  std::vector<pin::RigidConstraintData> cdata;
  pin::ProximalSettings settings;
  VectorXd v_next, q_next;
  double dt = 1e-3;

  explicit Bench(System & sys)
  : s(sys)
  , data(sys.model)
  {
    set_baumgarte(s, s.baumgarte_rate); // coopsim stabilises with the same rate
    for (const auto & c : s.contacts)
      cdata.push_back(pin::RigidConstraintData(c));
    init_constraint_dynamics(s, data, cdata);
    v_next.resize(s.model.nv);
    q_next.resize(s.model.nq);
  }

  double run()
  {
    const VectorXd & a = pin::constraintDynamics(s.model, data, s.q, s.v, s.tau, s.contacts, cdata, settings);
    v_next = s.v + dt * a;
    pin::integrate(s.model, s.q, v_next * dt, q_next);
    return q_next[0] + data.lambda_c[0];
  }
};

int time_it(System & s, int batches, int batch)
{
  Bench b(s);
  std::vector<double> per_eval;
  double sum = 0.0;
  for (int k = 0; k < batches; ++k)
  {
    const auto start = std::chrono::steady_clock::now();
    for (int r = 0; r < batch; ++r)
    {
      sum += b.run();
      asm volatile("" : : "g"(&sum) : "memory");
    }
    const auto end = std::chrono::steady_clock::now();
    per_eval.push_back(std::chrono::duration<double, std::nano>(end - start).count() / batch);
  }
  std::sort(per_eval.begin(), per_eval.end());
  std::printf(
    "pinocchio constraintDynamics + integrate: median %.1f ns, p10 %.1f ns, fastest batch %.1f ns (%d batches of %d; checksum %e)\n",
    per_eval[per_eval.size() / 2], per_eval[per_eval.size() / 10], per_eval[0], batches, batch, sum);
  return 0;
}

int count(System & s, long n)
{
  Bench b(s);
  double sum = 0.0;
  for (long k = 0; k < n; ++k)
  {
    sum += b.run();
    asm volatile("" : : "g"(&sum) : "memory");
  }
  std::printf("pinocchio: %ld evaluations (checksum %e)\n", n, sum);
  return 0;
}

int main(int argc, char ** argv)
{
  const char * usage = "usage: constraint_dynamics check SYSTEM | time SYSTEM BATCHES BATCH | count SYSTEM N\n";
  if (argc < 3)
  {
    std::fputs(usage, stderr);
    return 2;
  }
  try
  {
    const std::string mode = argv[1];
    System s = build(argv[2]);
    if (mode == "check")
      return check(s);
    if (mode == "time")
      return time_it(s, argc > 3 ? std::atoi(argv[3]) : 200, argc > 4 ? std::atoi(argv[4]) : 1000);
    if (mode == "count")
      return count(s, argc > 3 ? std::atol(argv[3]) : 10000);
    std::fputs(usage, stderr);
    return 2;
  }
  catch (const std::exception & e)
  {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
