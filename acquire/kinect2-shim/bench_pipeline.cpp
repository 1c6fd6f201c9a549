// What libfreenect2's own per-frame work costs on this PC, without a
// Kinect v2: the depth packet pipelines (cpu, cl, gl, cuda: whichever the
// library was built with), the colour JPEG decode, and Registration::apply.
// The figures say how much of a field PC's CPU one camera takes before pcs
// sees a frame (docs/FIELD-PC.md, "What a Kinect v2 costs").
//
// What it is not: part of pcs (no Rust links it) or a test; the depth
// figures are of synthetic packets, so they show the pipeline's cost, not
// its output.
//
// How: each depth pipeline is given a synthetic raw depth packet (10
// sub-images of 512×424 at 11 bits, the size a Kinect v2 sends), one at a
// time; the time from handing it over to the depth frame's delivery is the
// pipeline's cost per frame. The IR tables and the configuration are loaded
// through a file-less Freenect2Replay device (public API); the packets go
// to the pipeline's depth processor, whose virtual functions the internal
// headers of the libfreenect2 source tree declare (nothing hidden is
// linked). The colour decode times libturbojpeg's tjDecompress2 of a
// synthetic 1920×1080 4:2:2 JPEG to BGRX, what libfreenect2's TurboJPEG
// processor does per colour frame; Registration::apply is timed on
// synthetic frames with typical camera parameters.
//
// Build, with the libfreenect2 that is installed (pkg-config) and the
// source tree it was built from in $LIBFREENECT2_SRC (docs/FIELD-PC.md):
//
//   g++ -O2 -std=c++14 acquire/kinect2-shim/bench_pipeline.cpp -o /tmp/k2-bench
//       -I"$LIBFREENECT2_SRC/include/internal" $(pkg-config --cflags --libs freenect2)
//       -lturbojpeg -pthread                                     (one command)
//   /tmp/k2-bench            # every pipeline built, 100 depth frames each
//   /tmp/k2-bench cpu 200    # one pipeline, 200 frames
//
// Output: one line per measurement: median / p90 / max wall ms per frame,
// and the process's CPU time per frame (all threads).

#include <libfreenect2/config.h>
#include <libfreenect2/frame_listener.hpp>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/logger.h>
#include <libfreenect2/packet_pipeline.h>
#include <libfreenect2/registration.h>
// Internal headers of the libfreenect2 source tree (-I SRC/include/internal):
// only for the layout of DepthPacket and P0TablesResponse, and for calling
// the depth processor's virtual functions; nothing hidden is linked.
#include <libfreenect2/depth_packet_processor.h>
#include <libfreenect2/protocol/response.h>
#include <turbojpeg.h>

#include <algorithm>
#include <ctime>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

using Clock = std::chrono::steady_clock;

namespace {

// Raw depth packet of a Kinect v2: 10 sub-images of 512×424 pixels, 11 bits each.
const size_t kDepthPacketBytes = 10 * 512 * 424 * 11 / 8;

// Typical factory values of a Kinect v2's IR camera (the xz tables the
// depth pipeline uses are computed from them).
libfreenect2::Freenect2Device::IrCameraParams ir_params() {
    libfreenect2::Freenect2Device::IrCameraParams p{};
    p.fx = 365.5f;
    p.fy = 365.5f;
    p.cx = 257.0f;
    p.cy = 205.0f;
    p.k1 = 0.09f;
    p.k2 = -0.27f;
    p.k3 = 0.09f;
    return p;
}

// A colour camera mapping the depth image onto the middle of the colour
// image, as a real one does (Registration's cost depends on where it reads).
libfreenect2::Freenect2Device::ColorCameraParams colour_params() {
    libfreenect2::Freenect2Device::ColorCameraParams p{};
    p.fx = 1081.37f;
    p.fy = 1081.37f;
    p.cx = 959.5f;
    p.cy = 539.5f;
    p.shift_d = 863.0f;
    p.shift_m = 52.0f;
    p.mx_x1y0 = 0.651f;
    p.my_x0y1 = 0.651f;
    return p;
}

// CPU time of the whole process (every thread: libfreenect2's and pocl's
// too), in ms: less disturbed than wall time on a machine shared with
// other work.
double process_cpu_ms() {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return double(t.tv_sec) * 1e3 + double(t.tv_nsec) / 1e6;
}

struct Stats {
    std::vector<double> ms;
    double cpu_ms = 0; // process CPU time over all frames measured
    void print(const std::string &what) const {
        if (ms.empty()) {
            std::printf("%-28s no frames\n", what.c_str());
            return;
        }
        std::vector<double> s = ms;
        std::sort(s.begin(), s.end());
        auto at = [&](double q) { return s[std::min(s.size() - 1, size_t(q * (s.size() - 1) + 0.5))]; };
        std::printf("%-28s %4zu frames  median %6.2f  p90 %6.2f  max %6.2f ms/frame,"
                    "  CPU %6.2f ms/frame\n",
                    what.c_str(), s.size(), at(0.5), at(0.9), s.back(), cpu_ms / double(s.size()));
    }
};

// Counts the depth frames a pipeline delivers, and wakes the feeder.
class Timing : public libfreenect2::FrameListener {
  public:
    bool onNewFrame(libfreenect2::Frame::Type type, libfreenect2::Frame *) override {
        if (type != libfreenect2::Frame::Depth) return false;
        {
            std::lock_guard<std::mutex> lock(mutex_);
            delivered_.push_back(Clock::now());
        }
        woken_.notify_all();
        return false; // the pipeline keeps (and reuses) the frame
    }
    // When frame number `n` (from 1) was delivered, or nullopt after `patience`.
    bool wait(size_t n, std::chrono::seconds patience, Clock::time_point &at) {
        std::unique_lock<std::mutex> lock(mutex_);
        if (!woken_.wait_for(lock, patience, [&] { return delivered_.size() >= n; })) return false;
        at = delivered_[n - 1];
        return true;
    }

  private:
    std::mutex mutex_;
    std::condition_variable woken_;
    std::vector<Clock::time_point> delivered_;
};

libfreenect2::PacketPipeline *make_pipeline(const std::string &name) {
    if (name == "cpu") return new libfreenect2::CpuPacketPipeline();
#ifdef LIBFREENECT2_WITH_OPENGL_SUPPORT
    if (name == "gl") return new libfreenect2::OpenGLPacketPipeline();
#endif
#ifdef LIBFREENECT2_WITH_OPENCL_SUPPORT
    if (name == "cl") return new libfreenect2::OpenCLPacketPipeline();
#endif
#ifdef LIBFREENECT2_WITH_CUDA_SUPPORT
    if (name == "cuda") return new libfreenect2::CudaPacketPipeline();
#endif
    return nullptr;
}

void bench_depth(const std::string &name, int frames) {
    libfreenect2::PacketPipeline *pipeline = make_pipeline(name);
    if (pipeline == nullptr) {
        std::printf("%-28s not built into this libfreenect2\n", ("depth " + name).c_str());
        return;
    }
    // A replay device with no files: the public way to have libfreenect2
    // load the IR camera's tables and the configuration into the pipeline.
    // Its thread is never started; packets are fed here, one at a time.
    libfreenect2::Freenect2Replay replay;
    libfreenect2::Freenect2Device *device = replay.openDevice({}, pipeline);
    Timing timing;
    libfreenect2::Freenect2Device::Config config;
    config.MaxDepth = 8.0f; // what pcs sets
    device->setIrCameraParams(ir_params());
    device->setConfiguration(config);
    device->setIrAndDepthFrameListener(&timing);
    libfreenect2::DepthPacketProcessor *processor = pipeline->getDepthPacketProcessor();

    // The P0 phase tables a device sends at start, with the values its
    // first row has.
    std::vector<unsigned char> p0(sizeof(libfreenect2::protocol::P0TablesResponse));
    // Written through memcpy: the packed struct's members may be unaligned.
    const uint16_t first_rows[3] = {0x2c9a, 0x08ec, 0x42e8};
    for (int t = 0; t < 3; ++t) {
        unsigned char *start = p0.data() + (t == 0   ? offsetof(libfreenect2::protocol::P0TablesResponse, p0table0)
                                            : t == 1 ? offsetof(libfreenect2::protocol::P0TablesResponse, p0table1)
                                                     : offsetof(libfreenect2::protocol::P0TablesResponse, p0table2));
        for (size_t i = 0; i < 512 * 424; ++i) std::memcpy(start + 2 * i, &first_rows[t], 2);
    }
    processor->loadP0TablesFromCommandResponse(p0.data(), p0.size());

    std::vector<unsigned char> synthetic(kDepthPacketBytes);
    uint32_t seed = 42;
    for (auto &b : synthetic) {
        seed = seed * 1664525u + 1013904223u;
        b = seed >> 24;
    }
    Stats stats;
    double cpu_start = 0;
    // Frame 0 carries start-up (OpenCL builds its kernels): not counted.
    for (int i = 0; i <= frames; ++i) {
        // ready(): the pipeline's thread waits for a packet (it has
        // released the last one).
        while (!processor->ready()) std::this_thread::sleep_for(std::chrono::microseconds(100));
        // The packet in memory of its own (`memory` null, so the pipeline
        // releases nothing): the replay device holds one of the pipeline's
        // two pool buffers, and the processors read `buffer` only.
        libfreenect2::DepthPacket packet{};
        packet.buffer = synthetic.data();
        packet.buffer_length = kDepthPacketBytes;
        packet.sequence = uint32_t(i);
        packet.timestamp = uint32_t(i) * 267; // 0.125 ms units, 30 fps
        const auto fed = Clock::now();
        processor->process(packet);
        Clock::time_point delivered;
        if (!timing.wait(size_t(i) + 1, std::chrono::seconds(60), delivered)) {
            std::printf("%-28s no frame for a packet within 60 s\n", ("depth " + name).c_str());
            break;
        }
        if (i > 0) stats.ms.push_back(std::chrono::duration<double, std::milli>(delivered - fed).count());
        if (i == 0) cpu_start = process_cpu_ms();
    }
    stats.cpu_ms = process_cpu_ms() - cpu_start;
    stats.print("depth " + name);
    device->setIrAndDepthFrameListener(nullptr);
    device->close();
    delete device;
}

void bench_colour(int frames) {
    const int w = 1920, h = 1080;
    // Smooth gradients with a little noise: compresses like a scene, not
    // like white noise (far slower) or a flat image (far faster).
    std::vector<unsigned char> bgrx(size_t(w) * h * 4);
    uint32_t seed = 12345;
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            seed = seed * 1664525u + 1013904223u;
            unsigned char n = (seed >> 24) & 15;
            unsigned char *p = &bgrx[(size_t(y) * w + x) * 4];
            p[0] = (unsigned char)(x / 8 + n);
            p[1] = (unsigned char)(y / 5 + n);
            p[2] = (unsigned char)((x + y) / 12 + n);
            p[3] = 0;
        }
    tjhandle encoder = tjInitCompress();
    unsigned char *jpeg = nullptr;
    unsigned long jpeg_size = 0;
    if (tjCompress2(encoder, bgrx.data(), w, 0, h, TJPF_BGRX, &jpeg, &jpeg_size, TJSAMP_422, 90,
                    0) != 0) {
        std::printf("colour: cannot encode the test JPEG: %s\n", tjGetErrorStr());
        return;
    }
    tjDestroy(encoder);
    tjhandle decoder = tjInitDecompress();
    Stats stats;
    const double cpu_start = process_cpu_ms();
    for (int i = 0; i < frames; ++i) {
        auto t0 = Clock::now();
        tjDecompress2(decoder, jpeg, jpeg_size, bgrx.data(), w, w * 4, h, TJPF_BGRX, TJFLAG_FASTDCT);
        stats.ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    }
    stats.cpu_ms = process_cpu_ms() - cpu_start;
    tjDestroy(decoder);
    tjFree(jpeg);
    char what[64];
    std::snprintf(what, sizeof what, "colour jpeg %lu kB", jpeg_size / 1024);
    stats.print(what);
}

void bench_registration(int frames) {
    libfreenect2::Registration registration(ir_params(), colour_params());
    libfreenect2::Frame colour(1920, 1080, 4);
    libfreenect2::Frame depth(512, 424, 4);
    libfreenect2::Frame undistorted(512, 424, 4);
    libfreenect2::Frame registered(512, 424, 4);
    std::memset(colour.data, 100, 1920 * 1080 * 4);
    float *d = reinterpret_cast<float *>(depth.data);
    for (int i = 0; i < 512 * 424; ++i) d[i] = 1000.0f + float(i % 512) * 8.0f;
    Stats stats;
    const double cpu_start = process_cpu_ms();
    for (int i = 0; i < frames; ++i) {
        auto t0 = Clock::now();
        registration.apply(&colour, &depth, &undistorted, &registered);
        stats.ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    }
    stats.cpu_ms = process_cpu_ms() - cpu_start;
    stats.print("registration apply");
}

} // namespace

int main(int argc, char **argv) {
    std::setvbuf(stdout, nullptr, _IOLBF, 0);
    libfreenect2::setGlobalLogger(libfreenect2::createConsoleLogger(libfreenect2::Logger::Warning));
    std::vector<std::string> pipelines;
    if (argc > 1) {
        pipelines.push_back(argv[1]);
    } else {
        pipelines = {"cpu", "gl", "cl", "cuda"};
    }
    int frames = argc > 2 ? std::atoi(argv[2]) : 100;
    if (frames <= 0) {
        std::fprintf(stderr, "usage: %s [cpu|gl|cl|cuda [FRAMES]]\n", argv[0]);
        return 2;
    }
    std::printf("%u hardware threads\n", std::thread::hardware_concurrency());
    for (const auto &name : pipelines) bench_depth(name, frames);
    if (argc <= 1) {
        bench_colour(frames);
        bench_registration(frames);
    }
    return 0;
}
