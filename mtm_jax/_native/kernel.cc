// The exact MTM solver's batch driver (morph.h solves one problem), with two bindings:
//
// - an XLA FFI handler for CPUs (mtm_morph_f64 / mtm_morph_f32), which mtm_jax._native calls
//   through jax.ffi.ffi_call: JAX in, JAX out, under the caller's jit and vmap; problems are
//   spread over XLA's intra-op thread pool;
// - solve(), a function of this Python module for numpy in, numpy out (float64 buffers), which
//   releases the GIL and spreads problems over threads of its own: no XLA program, so nothing
//   to compile for a new shape.
//
// One batch: inputs (..., T, D) demos and bounds, (..., D) starts and goals, where each input's
// leading (batch) dimensions are either the outputs' or 1 (broadcast: one shared demo, bounds
// without a query axis, and jax.vmap's "expand_dims" batching, which adds a leading 1 to
// unbatched inputs). Each problem (a query's dimension) is solved start to finish in
// thread-local scratch, in float64 whatever the buffers' type.
#include <Python.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "morph.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace mtm {
namespace {

// Bumped whenever the kernel's interface or results change; mtm_jax._native checks it so that a
// stale build is not used.
constexpr int kKernelVersion = 2;

constexpr int kMaxRank = 16;

// About 64k samples per chunk of problems: large enough that scheduling costs nothing, small
// enough that the threads share a batch evenly.
constexpr int64_t kChunkSamples = 65536;

// Offsets of one input's batch elements: its leading dimensions broadcast against the outputs'.
struct Broadcast {
  int rank = 0;
  int64_t stride[kMaxRank] = {};  // element stride per output batch dimension (0: broadcast)

  int64_t Offset(int64_t q, const int64_t* out_dims) const {
    int64_t off = 0;
    for (int i = rank - 1; i >= 0; --i) {
      off += (q % out_dims[i]) * stride[i];
      q /= out_dims[i];
    }
    return off;
  }
};

// in_dims: the input's dimensions, of which the last `core` belong to one query. Returns an
// error message, empty if the shapes broadcast.
std::string MakeBroadcast(const char* name, const int64_t* in_dims, int in_rank, int core,
                          const std::vector<int64_t>& out_batch, Broadcast* b) {
  const int rank = in_rank - core;
  if (rank != static_cast<int>(out_batch.size()))
    return std::string(name) + ": its batch rank does not match the outputs'";
  int64_t stride = 1;
  for (int i = rank; i < in_rank; ++i) stride *= in_dims[i];
  b->rank = rank;
  for (int i = rank - 1; i >= 0; --i) {
    if (in_dims[i] != 1 && in_dims[i] != out_batch[i])
      return std::string(name) + ": batch dimension " + std::to_string(i) +
             " is neither 1 nor the outputs'";
    b->stride[i] = in_dims[i] == 1 ? 0 : stride;
    stride *= in_dims[i];
  }
  return "";
}

// SolveOne compiled twice: four doubles at a time for AVX2 (x86-64-v3), two for any x86-64 (or
// another CPU), the first where the CPU has it. Floating-point contraction is off, so both give
// the same bits.
#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target("arch=x86-64-v3"), flatten)) Answer SolveWide(Workspace& ws, int64_t n,
                                                             double start, double goal,
                                                             const Options& opt) {
  return SolveOne<4>(ws, n, start, goal, opt);
}

bool HasAvx2() {
  static const bool has = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return has;
}
#endif

Answer Solve(Workspace& ws, int64_t n, double start, double goal, const Options& opt) {
#if defined(__x86_64__) && defined(__GNUC__)
  if (HasAvx2()) return SolveWide(ws, n, start, goal, opt);
#endif
  return SolveOne<2>(ws, n, start, goal, opt);
}

// IEEE arithmetic for the scope: XLA's CPU threads flush subnormals to zero (FTZ/DAZ), which
// would read a subnormal input as 0 instead of reporting it OUT_OF_RANGE, and give other bits
// than the numpy binding.
class IeeeMode {
 public:
#if defined(__SSE__)
  IeeeMode() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ & ~0x8040u); }
  ~IeeeMode() { _mm_setcsr(saved_); }

 private:
  unsigned saved_;
#endif
};

Workspace& ThreadWorkspace() {
  static thread_local Workspace ws;
  return ws;
}

// A batch: typed pointers, the broadcast of each input, the output batch shape.
template <typename T>
struct Batch {
  const T *demos, *starts, *goals, *lower, *upper;
  T *x, *cost, *kkt, *violation;
  int32_t *status, *iterations;
  Broadcast bd, bs, bg, bl, bu;
  std::vector<int64_t> out_batch;
  int64_t t_len = 0, dims = 0, queries = 0;

  // Shapes: the outputs' batch dims come from x's; returns an error message or "".
  std::string Shape(const int64_t* xd, int x_rank, const int64_t* dd, int d_rank,
                    const int64_t* sd, int s_rank, const int64_t* gd, int g_rank,
                    const int64_t* ld, int l_rank, const int64_t* ud, int u_rank) {
    if (x_rank < 3) return "x: expected (..., T, D)";
    if (x_rank - 2 > kMaxRank) return "too many batch dimensions";
    t_len = xd[x_rank - 2];
    dims = xd[x_rank - 1];
    if (t_len < 3) return "need T >= 3 samples";
    out_batch.assign(xd, xd + x_rank - 2);
    queries = 1;
    for (int64_t s : out_batch) queries *= s;
    struct In { const char* name; const int64_t* d; int rank; int core; Broadcast* b; int64_t t; };
    for (const In& in : {In{"demos", dd, d_rank, 2, &bd, 1}, In{"starts", sd, s_rank, 1, &bs, 0},
                         In{"goals", gd, g_rank, 1, &bg, 0}, In{"lower", ld, l_rank, 2, &bl, 1},
                         In{"upper", ud, u_rank, 2, &bu, 1}}) {
      if (in.rank < in.core) return std::string(in.name) + ": too few dimensions";
      if (in.d[in.rank - 1] != dims || (in.t && in.d[in.rank - 2] != t_len))
        return std::string(in.name) + ": its (T, D) do not match the outputs'";
      std::string err = MakeBroadcast(in.name, in.d, in.rank, in.core, out_batch, in.b);
      if (!err.empty()) return err;
    }
    return "";
  }

  int64_t problems() const { return queries * dims; }

  void Run(int64_t begin, int64_t end, const Options& opt) const {
    IeeeMode ieee;
    Workspace& ws = ThreadWorkspace();
    ws.Resize(t_len);
    const int64_t* ob = out_batch.data();
    for (int64_t p = begin; p < end; ++p) {
      const int64_t q = p / dims, j = p % dims;
      const T* demo = demos + bd.Offset(q, ob) + j;
      const T* lo = lower + bl.Offset(q, ob) + j;
      const T* hi = upper + bu.Offset(q, ob) + j;
      for (int64_t t = 0; t < t_len; ++t) {  // one dimension's samples, contiguous
        ws.demo[t] = static_cast<double>(demo[t * dims]);
        ws.lower[t] = static_cast<double>(lo[t * dims]);
        ws.upper[t] = static_cast<double>(hi[t * dims]);
      }
      const double start = static_cast<double>(starts[bs.Offset(q, ob) + j]);
      const double goal = static_cast<double>(goals[bg.Offset(q, ob) + j]);
      const Answer ans = Solve(ws, t_len, start, goal, opt);
      T* out = x + q * t_len * dims + j;
      for (int64_t t = 0; t < t_len; ++t) out[t * dims] = static_cast<T>(ws.x[t]);
      cost[p] = static_cast<T>(ans.cost);
      status[p] = ans.status;
      kkt[p] = static_cast<T>(ans.kkt);
      iterations[p] = ans.iterations;
      violation[p] = static_cast<T>(ans.max_violation);
    }
  }
};

// Chunks of [0, n) handed out to workers by an atomic counter; Wait() returns when every chunk
// is done. Late workers find no chunk left and touch only the shared counters.
struct Chunks {
  std::atomic<int64_t> next{0}, done{0};
  int64_t n = 0, grain = 1, count = 0;
  std::mutex mutex;
  std::condition_variable cv;

  template <typename Body>
  void Work(const Body& body) {
    while (true) {
      const int64_t c = next.fetch_add(1);
      if (c >= count) return;
      body(c * grain, std::min(n, (c + 1) * grain));
      if (done.fetch_add(1) + 1 == count) {
        std::lock_guard<std::mutex> lock(mutex);
        cv.notify_all();
      }
    }
  }

  void Wait() {
    std::unique_lock<std::mutex> lock(mutex);
    cv.wait(lock, [&] { return done.load() == count; });
  }
};

// Run body over [0, n) on the calling thread and up to threads - 1 helpers started by spawn.
template <typename Body, typename Spawn>
void ParallelFor(int64_t n, int64_t grain, int64_t threads, const Body& body, Spawn spawn) {
  const int64_t count = (n + grain - 1) / grain;
  if (count <= 1 || threads <= 1) {
    body(0, n);
    return;
  }
  auto chunks = std::make_shared<Chunks>();
  chunks->n = n;
  chunks->grain = grain;
  chunks->count = count;
  const Body* body_ptr = &body;
  for (int64_t i = 0; i < std::min(threads, count) - 1; ++i)
    spawn([chunks, body_ptr]() { chunks->Work(*body_ptr); });
  chunks->Work(body);
  chunks->Wait();
}

Options MakeOptions(int64_t method, int64_t max_steps, int64_t careful_after,
                    int64_t max_ipm_iterations, int64_t max_knots, double ipm_tol,
                    double min_magnitude, double max_magnitude) {
  Options opt;
  opt.method = method;
  opt.max_steps = max_steps;
  opt.careful_after = careful_after;
  opt.max_ipm_iterations = max_ipm_iterations;
  opt.max_knots = max_knots;
  opt.ipm_tol = ipm_tol;
  opt.min_magnitude = min_magnitude;
  opt.max_magnitude = max_magnitude;
  return opt;
}

// --------------------------------------------------------------------------- XLA FFI binding

template <ffi::DataType DT>
ffi::Error Morph(ffi::ThreadPool pool, ffi::Buffer<DT> demos, ffi::Buffer<DT> starts,
                 ffi::Buffer<DT> goals, ffi::Buffer<DT> lower, ffi::Buffer<DT> upper,
                 ffi::ResultBuffer<DT> x, ffi::ResultBuffer<DT> cost,
                 ffi::ResultBuffer<ffi::S32> status, ffi::ResultBuffer<DT> kkt,
                 ffi::ResultBuffer<ffi::S32> iterations, ffi::ResultBuffer<DT> max_violation,
                 int64_t method, int64_t max_steps, int64_t careful_after,
                 int64_t max_ipm_iterations, int64_t max_knots, double ipm_tol,
                 double min_magnitude, double max_magnitude) {
  using T = ffi::NativeType<DT>;
  Batch<T> batch;
  auto dims = [](auto& buf) { return buf.dimensions(); };
  const auto xd = x->dimensions(), dd = dims(demos), sd = dims(starts), gd = dims(goals),
             ld = dims(lower), ud = dims(upper);
  const std::string err = batch.Shape(
      xd.begin(), static_cast<int>(xd.size()), dd.begin(), static_cast<int>(dd.size()),
      sd.begin(), static_cast<int>(sd.size()), gd.begin(), static_cast<int>(gd.size()),
      ld.begin(), static_cast<int>(ld.size()), ud.begin(), static_cast<int>(ud.size()));
  if (!err.empty()) return ffi::Error::InvalidArgument(err);
  batch.demos = demos.typed_data();
  batch.starts = starts.typed_data();
  batch.goals = goals.typed_data();
  batch.lower = lower.typed_data();
  batch.upper = upper.typed_data();
  batch.x = x->typed_data();
  batch.cost = cost->typed_data();
  batch.status = status->typed_data();
  batch.kkt = kkt->typed_data();
  batch.iterations = iterations->typed_data();
  batch.violation = max_violation->typed_data();
  const Options opt = MakeOptions(method, max_steps, careful_after, max_ipm_iterations,
                                  max_knots, ipm_tol, min_magnitude, max_magnitude);
  auto body = [&](int64_t begin, int64_t end) { batch.Run(begin, end, opt); };
  // XLA's pool runs a task on the calling thread where it has none: no deadlock either way.
  ParallelFor(batch.problems(), std::max<int64_t>(1, kChunkSamples / batch.t_len),
              pool.num_threads(), body, [&](auto task) { pool.Schedule(std::move(task)); });
  return ffi::Error::Success();
}

template <ffi::DataType DT>
auto Binding() {
  return ffi::Ffi::Bind()
      .Ctx<ffi::ThreadPool>()
      .template Arg<ffi::Buffer<DT>>()  // demos
      .template Arg<ffi::Buffer<DT>>()  // starts
      .template Arg<ffi::Buffer<DT>>()  // goals
      .template Arg<ffi::Buffer<DT>>()  // lower
      .template Arg<ffi::Buffer<DT>>()  // upper
      .template Ret<ffi::Buffer<DT>>()  // x
      .template Ret<ffi::Buffer<DT>>()  // cost
      .template Ret<ffi::Buffer<ffi::S32>>()  // status
      .template Ret<ffi::Buffer<DT>>()  // kkt_residual
      .template Ret<ffi::Buffer<ffi::S32>>()  // iterations
      .template Ret<ffi::Buffer<DT>>()  // max_violation
      .template Attr<int64_t>("method")
      .template Attr<int64_t>("max_steps")
      .template Attr<int64_t>("careful_after")
      .template Attr<int64_t>("max_ipm_iterations")
      .template Attr<int64_t>("max_knots")
      .template Attr<double>("ipm_tol")
      .template Attr<double>("min_magnitude")
      .template Attr<double>("max_magnitude");
}

}  // namespace
}  // namespace mtm

XLA_FFI_DEFINE_HANDLER_SYMBOL(MtmMorphF64, mtm::Morph<ffi::F64>, mtm::Binding<ffi::F64>());
XLA_FFI_DEFINE_HANDLER_SYMBOL(MtmMorphF32, mtm::Morph<ffi::F32>, mtm::Binding<ffi::F32>());

// --------------------------------------------------------------------------- Python module

namespace {

// Py_buffer views of the solve() arguments, released on exit.
struct Views {
  Py_buffer view[11];
  int held = 0;
  ~Views() {
    for (int i = 0; i < held; ++i) PyBuffer_Release(&view[i]);
  }
};

bool GetView(PyObject* obj, Py_buffer* view, const char* name, bool writable, char format) {
  const int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
  if (PyObject_GetBuffer(obj, view, flags) < 0) return false;
  const char f = view->format ? view->format[view->format[0] == '<' || view->format[0] == '='
                                                 ? 1 : 0] : 'B';
  const bool int32 = format == 'i' && (f == 'i' || (f == 'l' && view->itemsize == 4));
  if (!(format == 'd' ? (f == 'd' && view->itemsize == 8) : int32)) {
    PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %s array", name,
                 format == 'd' ? "float64" : "int32");
    PyBuffer_Release(view);
    return false;
  }
  return true;
}

std::vector<int64_t> Dims(const Py_buffer& v) {
  return std::vector<int64_t>(v.shape, v.shape + v.ndim);
}

}  // namespace

static PyObject* SolveNumpy(PyObject*, PyObject* args) {
  PyObject* obj[11];
  long long method, max_steps, careful_after, max_ipm_iterations, max_knots, threads;
  double ipm_tol, min_magnitude, max_magnitude;
  if (!PyArg_ParseTuple(args, "OOOOOOOOOOOLLLLLdddL", &obj[0], &obj[1], &obj[2], &obj[3],
                        &obj[4], &obj[5], &obj[6], &obj[7], &obj[8], &obj[9], &obj[10], &method,
                        &max_steps, &careful_after, &max_ipm_iterations, &max_knots, &ipm_tol,
                        &min_magnitude, &max_magnitude, &threads))
    return nullptr;
  static const char* names[11] = {"demos", "starts", "goals", "lower", "upper", "x",
                                  "cost", "status", "kkt_residual", "iterations",
                                  "max_violation"};
  Views views;
  for (int i = 0; i < 11; ++i) {
    const bool is_int = i == 7 || i == 9;
    if (!GetView(obj[i], &views.view[i], names[i], i >= 5, is_int ? 'i' : 'd')) return nullptr;
    views.held = i + 1;
  }
  const Py_buffer* v = views.view;
  mtm::Batch<double> batch;
  const auto xd = Dims(v[5]), dd = Dims(v[0]), sd = Dims(v[1]), gd = Dims(v[2]), ld = Dims(v[3]),
             ud = Dims(v[4]);
  const std::string err = batch.Shape(
      xd.data(), static_cast<int>(xd.size()), dd.data(), static_cast<int>(dd.size()),
      sd.data(), static_cast<int>(sd.size()), gd.data(), static_cast<int>(gd.size()),
      ld.data(), static_cast<int>(ld.size()), ud.data(), static_cast<int>(ud.size()));
  if (!err.empty()) {
    PyErr_SetString(PyExc_ValueError, err.c_str());
    return nullptr;
  }
  const int64_t per = batch.problems();
  for (int i : {6, 7, 8, 9, 10}) {
    if (v[i].len / v[i].itemsize != per) {
      PyErr_Format(PyExc_ValueError, "%s: expected %lld entries", names[i],
                   static_cast<long long>(per));
      return nullptr;
    }
  }
  batch.demos = static_cast<const double*>(v[0].buf);
  batch.starts = static_cast<const double*>(v[1].buf);
  batch.goals = static_cast<const double*>(v[2].buf);
  batch.lower = static_cast<const double*>(v[3].buf);
  batch.upper = static_cast<const double*>(v[4].buf);
  batch.x = static_cast<double*>(v[5].buf);
  batch.cost = static_cast<double*>(v[6].buf);
  batch.status = static_cast<int32_t*>(v[7].buf);
  batch.kkt = static_cast<double*>(v[8].buf);
  batch.iterations = static_cast<int32_t*>(v[9].buf);
  batch.violation = static_cast<double*>(v[10].buf);
  const mtm::Options opt = mtm::MakeOptions(method, max_steps, careful_after,
                                            max_ipm_iterations, max_knots, ipm_tol,
                                            min_magnitude, max_magnitude);
  Py_BEGIN_ALLOW_THREADS
  {
    std::vector<std::thread> helpers;
    auto body = [&](int64_t begin, int64_t end) { batch.Run(begin, end, opt); };
    mtm::ParallelFor(per, std::max<int64_t>(1, mtm::kChunkSamples / batch.t_len), threads, body,
                     [&](auto task) { helpers.emplace_back(std::move(task)); });
    for (std::thread& h : helpers) h.join();
  }
  Py_END_ALLOW_THREADS
  Py_RETURN_NONE;
}

static PyObject* Handlers(PyObject*, PyObject*) {
  PyObject* out = PyDict_New();
  if (!out) return nullptr;
  for (auto [name, fn] : {std::pair{"mtm_morph_f64", reinterpret_cast<void*>(MtmMorphF64)},
                          std::pair{"mtm_morph_f32", reinterpret_cast<void*>(MtmMorphF32)}}) {
    PyObject* capsule = PyCapsule_New(fn, nullptr, nullptr);
    if (!capsule || PyDict_SetItemString(out, name, capsule) < 0) {
      Py_XDECREF(capsule);
      Py_DECREF(out);
      return nullptr;
    }
    Py_DECREF(capsule);
  }
  return out;
}

static PyMethodDef kMethods[] = {
    {"handlers", Handlers, METH_NOARGS,
     "{target name: PyCapsule} of the kernel's XLA FFI handlers (CPU)."},
    {"solve", SolveNumpy, METH_VARARGS,
     "solve(demos, starts, goals, lower, upper, x, cost, status, kkt_residual, iterations, "
     "max_violation, method, max_steps, careful_after, max_ipm_iterations, max_knots, ipm_tol, "
     "min_magnitude, max_magnitude, threads): the kernel on float64 numpy buffers (outputs "
     "written in place), without the GIL."},
    {nullptr, nullptr, 0, nullptr},
};

static PyModuleDef kModule = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "The exact MTM solver's native kernel (see mtm_jax._native).", -1, kMethods,
};

PyMODINIT_FUNC PyInit__kernel(void) {
  PyObject* m = PyModule_Create(&kModule);
  if (m && PyModule_AddIntConstant(m, "KERNEL_VERSION", mtm::kKernelVersion) < 0) {
    Py_DECREF(m);
    return nullptr;
  }
  return m;
}
