// OctoMap's own ray traversals in C++ loops, timed inside C++: the fair baseline of benchmarks/map.py
// (no Python call per ray). Built against the OctoMap 1.10 headers and library that octomap-python's
// cmeel packages install (the same version the binding wraps).
#include <octomap/OcTree.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <ctime>

using octomap::OcTree;
using octomap::OcTreeKey;
using octomap::OcTreeNode;
using octomap::point3d;

static double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// CPU seconds of this thread (the loops are single-threaded): robust on a machine shared with other work.
static double thread_cpu_s() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

extern "C" {

void* tree_new(double res, double prob_hit, double prob_miss, double clamp_min, double clamp_max, double occ) {
  OcTree* t = new OcTree(res);
  t->setProbHit(prob_hit);
  t->setProbMiss(prob_miss);
  t->setClampingThresMin(clamp_min);
  t->setClampingThresMax(clamp_max);
  t->setOccupancyThres(occ);
  return t;
}

void tree_free(void* tree) { delete static_cast<OcTree*>(tree); }

// Set n voxels (centres xyz, (n,3) float64) to the given log-odds, then updateInnerOccupancy().
void tree_set(void* tree, int64_t n, const double* xyz, const float* log_odds) {
  OcTree* t = static_cast<OcTree*>(tree);
  for (int64_t i = 0; i < n; ++i) t->updateNode(point3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]), log_odds[i], true);
  t->updateInnerOccupancy();
}

// castRay(origin, direction, end, ignoreUnknownCells=true, maxRange) for n rays; returns the loop's wall
// seconds and writes its CPU seconds to *cpu_s.
double cast_rays(void* tree, int64_t n, const double* origins, const double* dirs, double max_range, uint8_t* hit,
                 double* end, double* cpu_s) {
  OcTree* t = static_cast<OcTree*>(tree);
  const double c0 = thread_cpu_s();
  auto t0 = std::chrono::steady_clock::now();
  for (int64_t i = 0; i < n; ++i) {
    point3d e;
    hit[i] = t->castRay(point3d(origins[3 * i], origins[3 * i + 1], origins[3 * i + 2]),
                        point3d(dirs[3 * i], dirs[3 * i + 1], dirs[3 * i + 2]), e, true, max_range);
    end[3 * i] = e.x();
    end[3 * i + 1] = e.y();
    end[3 * i + 2] = e.z();
  }
  *cpu_s = thread_cpu_s() - c0;
  return seconds_since(t0);
}

// The paper's information-gain marching (UPSTREAM.md 2.4 item 7) on the tree: samples at t = i * step,
// i < n_samples, along the normalised direction (double); keys outside [kmin, kmax] (the ROI's keys, offset
// removed) are ignored before the ray enters and end it after; search() per sample: no node counts as
// unknown, an occupied node ends the ray. Returns the loop's wall seconds, its CPU seconds in *cpu_s.
double march_rays(void* tree, int64_t n, const double* origins, const double* dirs, double step, int64_t n_samples,
                  const int64_t* kmin, const int64_t* kmax, int32_t* unknown, uint8_t* hit, double* cpu_s) {
  OcTree* t = static_cast<OcTree*>(tree);
  const double c0 = thread_cpu_s();
  auto t0 = std::chrono::steady_clock::now();
  for (int64_t r = 0; r < n; ++r) {
    double dx = dirs[3 * r], dy = dirs[3 * r + 1], dz = dirs[3 * r + 2];
    const double len = std::sqrt(dx * dx + dy * dy + dz * dz);
    dx /= len;
    dy /= len;
    dz /= len;
    bool inside = false;
    int32_t count = 0;
    uint8_t h = 0;
    for (int64_t i = 0; i < n_samples; ++i) {
      const double s = i * step;
      OcTreeKey k;
      if (!t->coordToKeyChecked(origins[3 * r] + s * dx, origins[3 * r + 1] + s * dy, origins[3 * r + 2] + s * dz, k))
        break;
      bool in = true;
      for (int a = 0; a < 3; ++a) {
        const int64_t kk = int64_t(k[a]) - 32768;
        if (kk < kmin[a] || kk > kmax[a]) in = false;
      }
      if (!in) {
        if (inside) break;
        continue;
      }
      inside = true;
      OcTreeNode* node = t->search(k);
      if (!node) {
        ++count;
      } else if (t->isNodeOccupied(node)) {
        h = 1;
        break;
      }
    }
    unknown[r] = count;
    hit[r] = h;
  }
  *cpu_s = thread_cpu_s() - c0;
  return seconds_since(t0);
}

}  // extern "C"
