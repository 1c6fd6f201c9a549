// The colour side's references: libfreenect2's Registration::apply on
// seeded synthetic inputs, the test JPEG (a rendered-looking 1920 x 1080
// scene encoded by TurboJPEG as the Kinect v2 sends it: baseline, 4:2:2)
// and TurboJPEG's decoding of it, as libfreenect2's colour processor calls
// it. See README.md ("Colour fixtures") for how to build and run this.
//
// The registration inputs are the ones ../src/synthetic.rs makes
// (synthetic_camera_params, synthetic_depth_mm, synthetic_colour_bgrx),
// step for step: change both together.
//
//   colour registration SEED OUT      undistorted depth and registered colour
//   colour scene-jpeg OUT.jpg         the test JPEG
//   colour turbo-rows IN.jpg OUT      TurboJPEG's BGR of rows 5, 32, 59, ...
//   colour restart-jpeg OUT.jpg OUT   a 96 x 48 JPEG with restart markers, its BGR
//   colour time IN.jpg FRAMES         TurboJPEG decode and Registration::apply, ms

#include <libfreenect2/frame_listener.hpp>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/registration.h>
#include <jpeglib.h>
#include <turbojpeg.h>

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
const int CW = 1920, CH = 1080, CPIXELS = CW * CH;
const uint64_t REGISTRATION_SEED_MIX = 0x7E6157E5C01D0B1Eull;
// Rows of the TurboJPEG reference: every 27th from 5 (27 is prime to the
// 8-row blocks, so every row within a block is covered).
const int ROW_FIRST = 5, ROW_STEP = 27;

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

const double IR_BASE[9] = {365.456, 365.456, 254.878, 205.395, 0.0905474,
                           -0.26819, 0.0950862, 0.0,     0.0};
const double COLOUR_BASE[26] = {
    1081.37,     1081.37,     959.5,       539.5,       863.0,        52.0,
    0.000449294, 1.91656e-05, 4.82909e-05, 0.000353673, -2.44043e-05, -1.19426e-05,
    0.000988431, 0.642474,    0.00500649,  0.142021,    4.42793e-06,  0.000724863,
    0.000398557, 4.90383e-05, 0.000136024, 0.00107291,  -1.75543e-05, -0.00500407,
    0.644175,    0.0166977};

void camera_params(uint64_t seed, libfreenect2::Freenect2Device::IrCameraParams &ir,
                   libfreenect2::Freenect2Device::ColorCameraParams &c) {
    SplitMix64 rng(seed ^ REGISTRATION_SEED_MIX);
    auto next = [&](double base) {
        if (base == 0.0) return float(0.002 * (rng.uniform() - 0.5));
        return float(base * (1.0 + 0.02 * (rng.uniform() - 0.5)));
    };
    float i[9], k[26];
    for (int n = 0; n < 9; n++) i[n] = next(IR_BASE[n]);
    for (int n = 0; n < 26; n++) k[n] = next(COLOUR_BASE[n]);
    ir.fx = i[0], ir.fy = i[1], ir.cx = i[2], ir.cy = i[3];
    ir.k1 = i[4], ir.k2 = i[5], ir.k3 = i[6], ir.p1 = i[7], ir.p2 = i[8];
    c.fx = k[0], c.fy = k[1], c.cx = k[2], c.cy = k[3], c.shift_d = k[4], c.shift_m = k[5];
    float *mx[10] = {&c.mx_x3y0, &c.mx_x0y3, &c.mx_x2y1, &c.mx_x1y2, &c.mx_x2y0,
                     &c.mx_x0y2, &c.mx_x1y1, &c.mx_x1y0, &c.mx_x0y1, &c.mx_x0y0};
    float *my[10] = {&c.my_x3y0, &c.my_x0y3, &c.my_x2y1, &c.my_x1y2, &c.my_x2y0,
                     &c.my_x0y2, &c.my_x1y1, &c.my_x1y0, &c.my_x0y1, &c.my_x0y0};
    for (int n = 0; n < 10; n++) *mx[n] = k[6 + n];
    for (int n = 0; n < 10; n++) *my[n] = k[16 + n];
}

std::vector<float> depth_mm(uint64_t seed) {
    SplitMix64 rng(seed ^ REGISTRATION_SEED_MIX ^ 1);
    std::vector<float> depth(PIXELS);
    for (int i = 0; i < PIXELS; i++) {
        int x = i % W, y = i / W;
        uint64_t kind = rng.below(1000);
        double noise = 20.0 * (rng.uniform() - 0.5);
        double scene;
        if (x >= 150 && x < 230 && y >= 120 && y < 300)
            scene = 600.0;
        else if (x >= 330 && x < 400 && y >= 60 && y < 200)
            scene = 2000.0;
        else
            scene = 1200.0 + 4800.0 * double(x) / 512.0;
        depth[i] = kind < 30 ? 0.0f : float(std::floor((scene + noise) * 4.0) / 4.0);
    }
    return depth;
}

std::vector<uint8_t> colour_bgrx(uint64_t seed) {
    uint64_t k = SplitMix64(seed ^ REGISTRATION_SEED_MIX).next();
    uint8_t k0 = uint8_t(k), k1 = uint8_t(k >> 8), k2 = uint8_t(k >> 16);
    std::vector<uint8_t> bgrx(size_t(CPIXELS) * 4);
    for (int i = 0; i < CPIXELS; i++) {
        int x = i % CW, y = i / CW;
        bgrx[4 * i] = uint8_t(x % 256) ^ k0;
        bgrx[4 * i + 1] = uint8_t(y % 256) ^ k1;
        bgrx[4 * i + 2] = uint8_t(x / 256 + 8 * (y / 256)) ^ k2;
        bgrx[4 * i + 3] = 255;
    }
    return bgrx;
}

void write_file(const char *path, const std::vector<uint8_t> &bytes) {
    FILE *f = std::fopen(path, "wb");
    if (!f || std::fwrite(bytes.data(), 1, bytes.size(), f) != bytes.size() || std::fclose(f)) {
        std::fprintf(stderr, "%s: cannot write\n", path);
        std::exit(1);
    }
}

std::vector<uint8_t> read_file(const char *path) {
    FILE *f = std::fopen(path, "rb");
    if (!f) {
        std::fprintf(stderr, "%s: cannot read\n", path);
        std::exit(1);
    }
    std::vector<uint8_t> bytes;
    uint8_t buf[65536];
    size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) bytes.insert(bytes.end(), buf, buf + n);
    std::fclose(f);
    return bytes;
}

struct Registered {
    std::vector<float> undistorted;
    std::vector<uint32_t> registered;
};

Registered run_registration(uint64_t seed, std::vector<float> depth) {
    libfreenect2::Freenect2Device::IrCameraParams ir;
    libfreenect2::Freenect2Device::ColorCameraParams c;
    camera_params(seed, ir, c);
    libfreenect2::Registration registration(ir, c);
    std::vector<uint8_t> rgb = colour_bgrx(seed);
    libfreenect2::Frame rgb_frame(CW, CH, 4, rgb.data());
    libfreenect2::Frame depth_frame(W, H, 4, reinterpret_cast<unsigned char *>(depth.data()));
    libfreenect2::Frame undistorted(W, H, 4), registered(W, H, 4);
    registration.apply(&rgb_frame, &depth_frame, &undistorted, &registered);
    Registered out;
    const float *u = reinterpret_cast<const float *>(undistorted.data);
    const uint32_t *r = reinterpret_cast<const uint32_t *>(registered.data);
    out.undistorted.assign(u, u + PIXELS);
    out.registered.assign(r, r + PIXELS);
    return out;
}

// Byte planes (byte b of pixel i's value at b * PIXELS + i, little-endian):
// first the distorted pixel each undistorted pixel reads, plus 1 (0: none),
// as u32: libfreenect2's undistorted depth of a second run whose depth is
// i + 1 at pixel i (exact in f32), so the fixture holds the undistortion
// without the noisy depth values it copies; then the registered pixel (B,
// G, R, X) of the run on synthetic_depth_mm.
void registration_fixture(uint64_t seed, const char *out) {
    std::vector<float> index_depth(PIXELS);
    for (int i = 0; i < PIXELS; i++) index_depth[i] = float(i + 1);
    Registered index = run_registration(seed, index_depth);
    Registered r = run_registration(seed, depth_mm(seed));
    std::vector<uint8_t> bytes(size_t(PIXELS) * 8);
    for (int i = 0; i < PIXELS; i++) {
        uint32_t source = uint32_t(index.undistorted[i]);
        for (int b = 0; b < 4; b++) {
            bytes[size_t(b) * PIXELS + i] = uint8_t(source >> (8 * b));
            bytes[size_t(4 + b) * PIXELS + i] = uint8_t(r.registered[i] >> (8 * b));
        }
    }
    write_file(out, bytes);
}

// A RoboCup-looking frame: a wall with posters and a goal, a mown green
// field with white lines, a ball and two robots, with sensor-like noise
// and a lens vignette. Only C++ makes it: the JPEG itself is committed.
std::vector<uint8_t> scene_rgb() {
    std::vector<uint8_t> rgb(size_t(CPIXELS) * 3);
    SplitMix64 rng(0x5CE4E);
    const int horizon = 380;
    for (int y = 0; y < CH; y++) {
        for (int x = 0; x < CW; x++) {
            double r, g, b;
            if (y < horizon) {
                // Wall: a soft vertical gradient, posters, a goal.
                double t = double(y) / horizon;
                r = 170 + 30 * t, g = 168 + 25 * t, b = 160 + 20 * t;
                if (x > 200 && x < 520 && y > 80 && y < 300) r = 40, g = 70, b = 160;
                if (x > 1300 && x < 1700 && y > 60 && y < 260) {
                    r = 200, g = 40 + 0.3 * (x - 1300), b = 30;
                    if (((x / 40) + (y / 40)) % 2 == 0) r = 240, g = 220, b = 60;
                }
                if ((x > 760 && x < 780) || (x > 1140 && x < 1160) ||
                    (x >= 760 && x <= 1160 && y > 150 && y < 170))
                    if (y > 150) r = g = b = 245;
            } else {
                // Field: mowing stripes, grass texture, lines.
                double depth = double(y - horizon + 40) / (CH - horizon + 40);
                int stripe = int((x - 960) * depth / 160.0 + 100) % 2;
                r = 40, g = 120 + 18 * stripe, b = 45;
                double grass = std::sin(x * 0.9 + y * 1.7) * std::sin(x * 0.37 - y * 0.21);
                g += 14 * grass, r += 6 * grass;
                double cx = 960, cy = 700;
                double ex = (x - cx) / 420.0, ey = (y - cy) / 150.0;
                double ring = std::fabs(std::sqrt(ex * ex + ey * ey) - 1.0);
                bool line = ring < 0.02 || std::abs(y - 700) < 4 + int(6 * depth) ||
                            std::abs(y - horizon - 30) < 3;
                if (line) r = 235, g = 240, b = 235;
            }
            // Ball: orange, shaded.
            double bx = x - 1250.0, by = y - 820.0, bd = std::sqrt(bx * bx + by * by);
            if (bd < 55) {
                double shade = 1.0 - 0.5 * (bx + by) / 110.0;
                r = std::min(255.0, 240 * shade), g = 110 * shade, b = 20 * shade;
            }
            // Robots: dark bodies with a jersey patch.
            for (int k = 0; k < 2; k++) {
                int rx = k == 0 ? 520 : 1480, ry = k == 0 ? 420 : 460;
                int rw = k == 0 ? 180 : 150, rh = k == 0 ? 360 : 300;
                if (x >= rx && x < rx + rw && y >= ry && y < ry + rh) {
                    double s = 0.8 + 0.2 * double(x - rx) / rw;
                    r = 50 * s, g = 50 * s, b = 55 * s;
                    if (y > ry + rh / 4 && y < ry + rh / 2 && x > rx + 20 && x < rx + rw - 20) {
                        if (k == 0) r = 30, g = 60, b = 200;
                        else r = 210, g = 30, b = 40;
                    }
                }
            }
            // Vignette and sensor noise.
            double vx = (x - 960.0) / 960.0, vy = (y - 540.0) / 540.0;
            double v = 1.0 - 0.25 * (vx * vx + vy * vy);
            double n = 6.0 * (rng.uniform() + rng.uniform() - 1.0);
            double px[3] = {r * v + n, g * v + n, b * v + n};
            for (int c = 0; c < 3; c++)
                rgb[3 * (size_t(y) * CW + x) + c] =
                    uint8_t(std::max(0.0, std::min(255.0, std::floor(px[c] + 0.5))));
        }
    }
    return rgb;
}

void scene_jpeg(const char *out, int quality) {
    std::vector<uint8_t> rgb = scene_rgb();
    tjhandle tj = tjInitCompress();
    unsigned char *jpeg = nullptr;
    unsigned long len = 0;
    if (tjCompress2(tj, rgb.data(), CW, CW * 3, CH, TJPF_RGB, &jpeg, &len, TJSAMP_422, quality,
                    0) != 0) {
        std::fprintf(stderr, "tjCompress2: %s\n", tjGetErrorStr2(tj));
        std::exit(1);
    }
    write_file(out, std::vector<uint8_t>(jpeg, jpeg + len));
    std::printf("%s: %lu bytes (quality %d, 4:2:2)\n", out, len, quality);
    tjFree(jpeg);
    tjDestroy(tj);
}

// TurboJPEG's decoding as libfreenect2's TurboJpegRgbPacketProcessor calls
// it: BGRX, flags 0 (accurate integer IDCT, fancy upsampling).
std::vector<uint8_t> turbo_decode(tjhandle tj, const std::vector<uint8_t> &jpeg) {
    std::vector<uint8_t> bgrx(size_t(CPIXELS) * 4);
    if (tjDecompress2(tj, jpeg.data(), jpeg.size(), bgrx.data(), CW, CW * 4, CH, TJPF_BGRX, 0) !=
        0) {
        std::fprintf(stderr, "tjDecompress2: %s\n", tjGetErrorStr2(tj));
        std::exit(1);
    }
    return bgrx;
}

void turbo_rows(const char *in, const char *out) {
    std::vector<uint8_t> jpeg = read_file(in);
    tjhandle tj = tjInitDecompress();
    std::vector<uint8_t> bgrx = turbo_decode(tj, jpeg);
    tjDestroy(tj);
    std::vector<uint8_t> rows;
    for (int y = ROW_FIRST; y < CH; y += ROW_STEP)
        for (int x = 0; x < CW; x++)
            for (int c = 0; c < 3; c++) rows.push_back(bgrx[4 * (size_t(y) * CW + x) + c]);
    write_file(out, rows);
}

double median_ms(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

void time_both(const char *in, int frames) {
    std::vector<uint8_t> jpeg = read_file(in);
    tjhandle tj = tjInitDecompress();
    std::vector<uint8_t> bgrx(size_t(CPIXELS) * 4);
    std::vector<double> decode, apply;
    libfreenect2::Freenect2Device::IrCameraParams ir;
    libfreenect2::Freenect2Device::ColorCameraParams c;
    camera_params(1, ir, c);
    libfreenect2::Registration registration(ir, c);
    std::vector<float> depth = depth_mm(1);
    libfreenect2::Frame rgb_frame(CW, CH, 4, bgrx.data());
    libfreenect2::Frame depth_frame(W, H, 4, reinterpret_cast<unsigned char *>(depth.data()));
    libfreenect2::Frame undistorted(W, H, 4), registered(W, H, 4);
    for (int f = 0; f < frames; f++) {
        auto t0 = std::chrono::steady_clock::now();
        tjDecompress2(tj, jpeg.data(), jpeg.size(), bgrx.data(), CW, CW * 4, CH, TJPF_BGRX, 0);
        auto t1 = std::chrono::steady_clock::now();
        registration.apply(&rgb_frame, &depth_frame, &undistorted, &registered);
        auto t2 = std::chrono::steady_clock::now();
        decode.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
        apply.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
    }
    tjDestroy(tj);
    std::printf("TurboJPEG decode (BGRX, flags 0): median %.2f ms, best %.2f ms; "
                "Registration::apply: median %.2f ms, best %.2f ms (%d frames)\n",
                median_ms(decode), *std::min_element(decode.begin(), decode.end()),
                median_ms(apply), *std::min_element(apply.begin(), apply.end()), frames);
}

// A small 4:2:2 JPEG with restart markers every 5 MCUs (which TurboJPEG's
// own API cannot write: libjpeg's is used), and TurboJPEG's BGR decoding of
// it: the decoder's restart path against the reference.
void restart_jpeg(const char *out_jpeg, const char *out_bgr) {
    const int w = 96, h = 48;
    std::vector<uint8_t> rgb(size_t(w) * h * 3);
    SplitMix64 rng(0x4E57A47);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++)
                rgb[3 * (size_t(y) * w + x) + c] =
                    uint8_t((x * (c + 1) * 3 + y * (3 - c) * 5 + rng.below(40)) % 256);
    jpeg_compress_struct cinfo;
    jpeg_error_mgr jerr;
    cinfo.err = jpeg_std_error(&jerr);
    jpeg_create_compress(&cinfo);
    unsigned char *mem = nullptr;
    unsigned long mem_len = 0;
    jpeg_mem_dest(&cinfo, &mem, &mem_len);
    cinfo.image_width = w;
    cinfo.image_height = h;
    cinfo.input_components = 3;
    cinfo.in_color_space = JCS_RGB;
    jpeg_set_defaults(&cinfo);
    jpeg_set_quality(&cinfo, 90, TRUE);
    cinfo.comp_info[0].h_samp_factor = 2;
    cinfo.comp_info[0].v_samp_factor = 1;
    cinfo.restart_interval = 5;
    jpeg_start_compress(&cinfo, TRUE);
    while (cinfo.next_scanline < cinfo.image_height) {
        JSAMPROW row = &rgb[size_t(cinfo.next_scanline) * w * 3];
        jpeg_write_scanlines(&cinfo, &row, 1);
    }
    jpeg_finish_compress(&cinfo);
    std::vector<uint8_t> jpeg(mem, mem + mem_len);
    jpeg_destroy_compress(&cinfo);
    std::free(mem);
    write_file(out_jpeg, jpeg);
    tjhandle tj = tjInitDecompress();
    std::vector<uint8_t> bgr(size_t(w) * h * 3);
    if (tjDecompress2(tj, jpeg.data(), jpeg.size(), bgr.data(), w, w * 3, h, TJPF_BGR, 0) != 0) {
        std::fprintf(stderr, "tjDecompress2: %s\n", tjGetErrorStr2(tj));
        std::exit(1);
    }
    tjDestroy(tj);
    write_file(out_bgr, bgr);
}

} // namespace

int main(int argc, char **argv) {
    std::string mode = argc > 1 ? argv[1] : "";
    if (mode == "registration" && argc == 4) {
        registration_fixture(std::strtoull(argv[2], nullptr, 10), argv[3]);
    } else if (mode == "scene-jpeg" && (argc == 3 || argc == 4)) {
        scene_jpeg(argv[2], argc == 4 ? std::atoi(argv[3]) : 90);
    } else if (mode == "turbo-rows" && argc == 4) {
        turbo_rows(argv[2], argv[3]);
    } else if (mode == "restart-jpeg" && argc == 4) {
        restart_jpeg(argv[2], argv[3]);
    } else if (mode == "time" && argc == 4) {
        time_both(argv[2], std::atoi(argv[3]));
    } else {
        std::fprintf(stderr,
                     "usage: %s registration SEED OUT | scene-jpeg OUT.jpg [QUALITY] | "
                     "turbo-rows IN.jpg OUT | restart-jpeg OUT.jpg OUT.bgr | time IN.jpg FRAMES\n",
                     argv[0]);
        return 2;
    }
    return 0;
}
