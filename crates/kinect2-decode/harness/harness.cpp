// Runs libfreenect2's own CPU depth processor on seeded synthetic tables
// and packets, and writes what it outputs: the reference the Rust decoder
// (pcs-kinect2-decode) is tested against, and its speed on this machine.
//
// The generator is the one in ../src/synthetic.rs, step for step (its
// module docs specify it): change both together. See README.md for how to
// build and run this, and the fixture format.
//
// libfreenect2's processor is reached through public API only: a
// CpuPacketPipeline's depth processor, whose virtual functions (loading
// the tables, process()) the internal headers of the libfreenect2 source
// tree declare; process() runs on the calling thread and delivers the
// frames to the listener before it returns.

#include <libfreenect2/frame_listener.hpp>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/logger.h>
#include <libfreenect2/packet_pipeline.h>
// -I $LIBFREENECT2_SRC/include/internal
#include <libfreenect2/depth_packet_processor.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace {

const int W = 512, H = 424, PIXELS = W * H;
const size_t SUB_IMAGE_BYTES = size_t(PIXELS) * 11 / 8;
const size_t PACKET_BYTES = 10 * SUB_IMAGE_BYTES;
const size_t P0_OFFSETS[3] = {34, 34 + 2 * PIXELS + 4, 34 + 2 * (2 * PIXELS + 4)};
const size_t P0_BYTES = P0_OFFSETS[2] + 2 * PIXELS + 2;
const uint64_t PACKET_SEED_MIX = 0x5EED0FDE974DA7Aull;
const uint16_t P0_BASE[3] = {0x2c9a, 0x08ec, 0x42e8};
const float THETA[3] = {0.0f, 2.094395f, 4.18879f};
const double PI = 3.14159265358979323846;

struct SplitMix64 {
    uint64_t state;
    explicit SplitMix64(uint64_t seed) : state(seed) {}
    uint64_t next() {
        state += 0x9E3779B97F4A7C15ull;
        uint64_t z = state;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uniform() { return double(next() >> 11) * (1.0 / double(1ull << 53)); }
    uint64_t below(uint64_t n) { return next() % n; }
};

struct Tables {
    std::vector<unsigned char> p0_response;
    std::vector<float> x, z;
    std::vector<short> lut;
};

std::vector<short> lookup_table() {
    std::vector<short> lut(2048);
    short y = 0;
    for (int x = 0; x < 1024; x++) {
        unsigned inc = 1 << (x / 128 - (x >= 128));
        lut[x] = y;
        lut[1024 + x] = -y;
        y += inc;
    }
    lut[1024] = 32767;
    return lut;
}

Tables synthetic_tables(uint64_t seed) {
    SplitMix64 rng(seed);
    Tables t;
    t.p0_response.assign(P0_BYTES, 0);
    for (int k = 0; k < 3; ++k)
        for (int i = 0; i < PIXELS; ++i) {
            uint16_t v = uint16_t(P0_BASE[k] + uint16_t(rng.below(4096)) - 2048);
            t.p0_response[P0_OFFSETS[k] + 2 * i] = uint8_t(v);
            t.p0_response[P0_OFFSETS[k] + 2 * i + 1] = uint8_t(v >> 8);
        }
    t.x.resize(PIXELS);
    t.z.resize(PIXELS);
    for (int i = 0; i < PIXELS; ++i) {
        double x = double(i % W), y = double(i / W);
        double xu = (x + 0.5 - 257.0) / 365.5 * (1.0 + 0.02 * (rng.uniform() - 0.5));
        double yu = (y + 0.5 - 205.0) / 365.5;
        t.x[i] = float(8192.0 * xu);
        t.z[i] = float((6250.0 / 3.0) / std::sqrt(xu * xu + yu * yu + 1.0));
        if (rng.below(100) == 0) t.z[i] = 0.0f;
    }
    t.lut = lookup_table();
    return t;
}

double scene_depth_mm(int x, int y) {
    double xf = x, yf = y;
    if (x < 32) return 300.0 + 500.0 * yf / 424.0;
    if (x >= 448) return 7000.0 + 4000.0 * yf / 424.0;
    if (x >= 100 && x < 180 && y >= 150 && y < 260) return 1500.0;
    if (x >= 260 && x < 360 && y >= 60 && y < 140) return 3000.0 + xf;
    return 1000.0 + 6900.0 * yf / 424.0;
}

double scene_amplitude(int x, int y) {
    if (x >= 100 && x < 180 && y >= 150 && y < 260) return 1200.0;
    if (x >= 260 && x < 360 && y >= 60 && y < 140) return 250.0;
    return 400.0 + 600.0 * double(x) / 512.0;
}

uint16_t encode(const std::vector<short> &lut, int64_t v) {
    int64_t target = std::min<int64_t>(v < 0 ? -v : v, 32766);
    size_t lo = 0, hi = 1024;
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (int64_t(lut[mid]) < target)
            lo = mid + 1;
        else
            hi = mid;
    }
    size_t code = std::min<size_t>(lo, 1023);
    if (code > 0 && (target - int64_t(lut[code - 1])) <= std::llabs(int64_t(lut[code]) - target))
        code -= 1;
    return (v < 0 && code > 0) ? uint16_t(1024 + code) : uint16_t(code);
}

std::vector<unsigned char> synthetic_packet(const Tables &t, uint64_t seed) {
    SplitMix64 rng(seed ^ PACKET_SEED_MIX);
    std::vector<unsigned char> packet(PACKET_BYTES, 0);
    uint16_t codes[10];
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            uint64_t kind = rng.below(1000);
            if (kind < 5) {
                for (int i = 0; i < 9; ++i) codes[i] = 0;
            } else if (kind < 30) {
                for (int i = 0; i < 9; ++i) codes[i] = uint16_t(rng.below(2048));
            } else {
                double d = scene_depth_mm(x, y) + 2.0 * (rng.uniform() - 0.5);
                double amplitude;
                if (rng.below(20) == 0)
                    amplitude = 2.0 + 10.0 * rng.uniform();
                else
                    amplitude = scene_amplitude(x, y) * (1.0 + 0.01 * (rng.uniform() - 0.5));
                double offset = 100.0 + 200.0 * rng.uniform();
                double s = d / 9375.0;
                double cycles[3] = {5.0 * s, s, 7.5 * s};
                int flipped = (H - 1 - y) * W + x;
                for (int k = 0; k < 3; ++k) {
                    double phase = 2.0 * PI * (cycles[k] - std::floor(cycles[k]));
                    size_t at = P0_OFFSETS[k] + 2 * size_t(flipped);
                    uint16_t p0_raw = uint16_t(t.p0_response[at] | (t.p0_response[at + 1] << 8));
                    double p0 = -double(p0_raw) * 0.000031 * PI;
                    for (int j = 0; j < 3; ++j) {
                        double m = offset + amplitude * std::cos(p0 + double(THETA[j]) + phase);
                        codes[3 * k + j] = encode(t.lut, int64_t(std::floor(m + 0.5)));
                    }
                }
                if (kind < 10) codes[rng.below(9)] = 1024;
            }
            codes[9] = uint16_t(rng.below(2048));
            int row = y < H / 2 ? y + 212 : H - 1 - y;
            int position = x / 4 + 128 * (x % 4);
            for (int sub = 0; sub < 10; ++sub) {
                size_t bit = (sub * SUB_IMAGE_BYTES + size_t(row) * 704) * 8 + 11 * size_t(position);
                uint32_t word = uint32_t(codes[sub]) << (bit % 8);
                size_t bytes = (bit % 8 + 11 + 7) / 8;
                for (size_t b = 0; b < bytes; ++b) packet[bit / 8 + b] |= uint8_t(word >> (8 * b));
            }
        }
    return packet;
}

// Keeps copies of the last depth and IR frames.
class Keep : public libfreenect2::FrameListener {
  public:
    std::vector<float> depth, ir;
    bool onNewFrame(libfreenect2::Frame::Type type, libfreenect2::Frame *frame) override {
        const float *data = reinterpret_cast<const float *>(frame->data);
        if (type == libfreenect2::Frame::Depth) depth.assign(data, data + PIXELS);
        if (type == libfreenect2::Frame::Ir) ir.assign(data, data + PIXELS);
        return false; // the processor keeps its frames
    }
};

void usage(const char *me) {
    std::fprintf(stderr,
                 "usage: %s SEED OUT [--no-filters] [--max-depth M] [--time FRAMES]\n"
                 "  writes libfreenect2's depth and IR for synthetic tables and packet SEED\n"
                 "  to OUT (format in README.md); --time also prints its ms per frame\n",
                 me);
}

} // namespace

int main(int argc, char **argv) {
    if (argc < 3) {
        usage(argv[0]);
        return 2;
    }
    char *end = nullptr;
    const uint64_t seed = std::strtoull(argv[1], &end, 0);
    if (*end != '\0') {
        std::fprintf(stderr, "SEED: not a number: %s\n", argv[1]);
        return 2;
    }
    const std::string out_path = argv[2];
    libfreenect2::Freenect2Device::Config config;
    config.MaxDepth = 8.0f; // pcs's range
    int time_frames = 0;
    for (int i = 3; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--no-filters") {
            config.EnableBilateralFilter = false;
            config.EnableEdgeAwareFilter = false;
        } else if (a == "--max-depth" && i + 1 < argc) {
            config.MaxDepth = float(std::atof(argv[++i]));
        } else if (a == "--time" && i + 1 < argc) {
            time_frames = std::atoi(argv[++i]);
        } else {
            usage(argv[0]);
            return 2;
        }
    }
    libfreenect2::setGlobalLogger(libfreenect2::createConsoleLogger(libfreenect2::Logger::Warning));

    Tables tables = synthetic_tables(seed);
    std::vector<unsigned char> packet_bytes = synthetic_packet(tables, seed);

    libfreenect2::CpuPacketPipeline pipeline;
    libfreenect2::DepthPacketProcessor *processor = pipeline.getDepthPacketProcessor();
    Keep keep;
    processor->setFrameListener(&keep);
    processor->setConfiguration(config);
    processor->loadP0TablesFromCommandResponse(tables.p0_response.data(), tables.p0_response.size());
    processor->loadXZTables(tables.x.data(), tables.z.data());
    processor->loadLookupTable(tables.lut.data());

    libfreenect2::DepthPacket packet{};
    packet.buffer = packet_bytes.data();
    packet.buffer_length = packet_bytes.size();
    processor->process(packet);
    if (keep.depth.size() != size_t(PIXELS) || keep.ir.size() != size_t(PIXELS)) {
        std::fprintf(stderr, "libfreenect2 delivered no depth/IR frame\n");
        return 1;
    }

    // Depth as u32 half mm (0 only for exactly 0, NaN as 0xffffffff),
    // IR over 16 (the amplitude before libfreenect2's ×16 output
    // multiplier) as u16 rounded; stored as byte planes (every pixel's byte 0 of
    // depth, then byte 1, ... then IR's), which compress far better.
    std::vector<unsigned char> out(size_t(PIXELS) * 6);
    for (int i = 0; i < PIXELS; ++i) {
        float d = keep.depth[i];
        uint32_t q;
        if (d != d)
            q = 0xffffffffu;
        else if (d == 0.0f)
            q = 0;
        else
            q = std::max<uint32_t>(1, uint32_t(std::lround(double(d) * 2.0)));
        uint32_t ir = uint32_t(std::lround(double(keep.ir[i]) / 16.0));
        for (int b = 0; b < 4; ++b) out[size_t(b) * PIXELS + i] = uint8_t(q >> (8 * b));
        for (int b = 0; b < 2; ++b) out[size_t(4 + b) * PIXELS + i] = uint8_t(ir >> (8 * b));
    }
    FILE *f = std::fopen(out_path.c_str(), "wb");
    if (f == nullptr || std::fwrite(out.data(), 1, out.size(), f) != out.size() || std::fclose(f) != 0) {
        std::fprintf(stderr, "%s: cannot write\n", out_path.c_str());
        return 1;
    }

    if (time_frames > 0) {
        std::vector<double> ms;
        for (int i = 0; i < time_frames; ++i) {
            auto t0 = std::chrono::steady_clock::now();
            processor->process(packet);
            ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        }
        std::sort(ms.begin(), ms.end());
        auto at = [&](double q) { return ms[std::min(ms.size() - 1, size_t(q * double(ms.size() - 1) + 0.5))]; };
        std::printf("{\"libfreenect2_cpu_ms\": {\"p50\": %.3f, \"p99\": %.3f}, \"frames\": %d}\n", at(0.5),
                    at(0.99), time_frames);
    }
    return 0;
}
