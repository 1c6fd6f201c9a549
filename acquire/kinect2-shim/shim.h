/* The C interface of pcs's Kinect v2 shim (shim.cpp) over libfreenect2's
 * C++ API, for acquire's `kinect2` module (Rust FFI, acquire/src/kinect2/ffi.rs
 * mirrors every declaration here: change both together).
 *
 * What it is for: enumerate devices, open one with a chosen packet
 * pipeline, and hand out synchronised, registered 512×424 frames, or on
 * the pcs pipeline the raw packets, JPEGs and device tables.
 * What it is not: no conversion to pcs's frame format or decoding (plain
 * Rust, acquire/src/kinect2/convert.rs and raw.rs), no threads of its
 * own, no retry policy.
 *
 * Every function reports failure by its return value and writes a
 * NUL-terminated message into `err` (capacity `err_len`, may be 0). No C++
 * exception leaves the shim. */
#ifndef PCS_KINECT2_SHIM_H
#define PCS_KINECT2_SHIM_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Size of the depth, IR and registered images (the IR camera's). */
#define PCS_K2_WIDTH 512
#define PCS_K2_HEIGHT 424

/* Packet pipelines, as `--pipeline` names them. */
#define PCS_K2_PIPELINE_CPU 0
#define PCS_K2_PIPELINE_GL 1
#define PCS_K2_PIPELINE_CL 2
#define PCS_K2_PIPELINE_CUDA 3
/* libfreenect2's DumpPacketPipeline: raw depth packets and colour JPEGs,
 * decoded by pcs (pcs_k2_read_raw); always built. */
#define PCS_K2_PIPELINE_PCS 4

/* Bytes of a raw depth packet: ten 512×424 images of 11-bit codes. */
#define PCS_K2_DEPTH_PACKET_BYTES (10 * PCS_K2_WIDTH * PCS_K2_HEIGHT * 11 / 8)
/* Entries of the depth lookup table. */
#define PCS_K2_LUT_ENTRIES 2048

/* Capacity of the strings of a device's description, NUL included. */
#define PCS_K2_TEXT 64

typedef struct pcs_k2_device_info {
    char serial[PCS_K2_TEXT];
    char firmware[PCS_K2_TEXT];
} pcs_k2_device_info;

/* The IR camera's intrinsics (pixels), those of the undistorted depth. */
typedef struct pcs_k2_intrinsics {
    float fx;
    float fy;
    float cx;
    float cy;
} pcs_k2_intrinsics;

typedef struct pcs_k2_device pcs_k2_device;

/* Bit (1 << PCS_K2_PIPELINE_x) set for each pipeline libfreenect2 was
 * built with (cpu always). */
uint32_t pcs_k2_pipelines_built(void);

/* Writes up to `capacity` devices to `out`; returns how many are
 * connected (may exceed capacity), or -1 on error. Serials only
 * (`firmware` left ""): reading the firmware needs libfreenect2's
 * openDevice, which resets the device's USB connection, and would break
 * the stream of another process using it. */
int pcs_k2_list(pcs_k2_device_info *out, int capacity, char *err, size_t err_len);

/* Opens the device with serial `serial` (NULL or "": the first one) on
 * `pipeline` (PCS_K2_PIPELINE_PCS: raw, read with pcs_k2_read_raw;
 * otherwise decoded and registered by libfreenect2, read with
 * pcs_k2_read), sets the depth range to [0.5 m, max_depth_m], starts colour
 * and depth; with `colour_exposure_ms` > 0, fixes the colour camera's
 * exposure at it (libfreenect2's flicker-free semi-automatic exposure),
 * otherwise leaves the camera's automatic exposure. NULL on failure (no
 * such device, pipeline not built, USB error), with the reason in `err`. */
pcs_k2_device *pcs_k2_open(const char *serial, int pipeline, float max_depth_m,
                           float colour_exposure_ms, char *err, size_t err_len);

/* Serial, firmware version and IR intrinsics of an open device. */
void pcs_k2_describe(const pcs_k2_device *device, pcs_k2_device_info *info,
                     pcs_k2_intrinsics *intrinsics);

/* Waits up to `timeout_ms` for a synchronised colour+depth frame and
 * registers it: `depth_mm` gets the undistorted depth (float mm, 0 = no
 * reading), `bgrx` the colour registered to it (4 bytes a pixel, B G R X),
 * both PCS_K2_WIDTH × PCS_K2_HEIGHT; `device_timestamp` the depth frame's
 * device time (units of 0.125 ms, wraps at 2^32). Returns 0 with a frame,
 * 1 on timeout, -1 on error. */
int pcs_k2_read(pcs_k2_device *device, int timeout_ms, float *depth_mm, uint32_t *bgrx,
                uint32_t *device_timestamp, uint32_t *sequence, char *err, size_t err_len);

/* libfreenect2's IrCameraParams (fx fy cx cy k1 k2 k3 p1 p2) and
 * ColorCameraParams (fx fy cx cy shift_d shift_m mx_x3y0 … my_x0y0), each
 * as floats in the order libfreenect2.hpp declares them. */
typedef struct pcs_k2_camera_params {
    float ir[9];
    float colour[26];
} pcs_k2_camera_params;

/* The factory camera parameters of an open device (any pipeline). */
void pcs_k2_camera_params_of(const pcs_k2_device *device, pcs_k2_camera_params *params);

/* On PCS_K2_PIPELINE_PCS: the device's depth decoding tables, as the
 * DumpPacketPipeline holds them after start: the P0 tables command
 * response (`*p0_len` set to its length; fails if above `p0_capacity`),
 * the x and z tables (PCS_K2_WIDTH × PCS_K2_HEIGHT floats each) and the
 * lookup table (PCS_K2_LUT_ENTRIES). Returns 0, or -1 with the reason. */
int pcs_k2_raw_tables(const pcs_k2_device *device, uint8_t *p0, size_t p0_capacity,
                      size_t *p0_len, float *x_table, float *z_table, int16_t *lut, char *err,
                      size_t err_len);

/* What came with one raw frame. */
typedef struct pcs_k2_raw_info {
    uint32_t depth_timestamp; /* 0.125 ms ticks, wraps at 2^32 */
    uint32_t depth_sequence;
    uint32_t colour_timestamp;
    uint32_t colour_sequence;
    float exposure;
    float gain;
    float gamma;
} pcs_k2_raw_info;

/* On PCS_K2_PIPELINE_PCS: waits up to `timeout_ms` for a synchronised
 * raw depth packet and colour JPEG, copies the packet into `packet`
 * (PCS_K2_DEPTH_PACKET_BYTES; a packet of another length is an error) and
 * the JPEG into `jpeg` (`*jpeg_len` its length; one above `jpeg_capacity`
 * is an error). Returns 0 with a frame, 1 on timeout, -1 on error. */
int pcs_k2_read_raw(pcs_k2_device *device, int timeout_ms, uint8_t *packet, uint8_t *jpeg,
                    size_t jpeg_capacity, size_t *jpeg_len, pcs_k2_raw_info *info, char *err,
                    size_t err_len);

/* The last error or warning libfreenect2 logged in this process ("" if
 * none), for messages after a timeout. */
void pcs_k2_last_log(char *out, size_t out_len);

/* Stops and closes the device; NULL is allowed. */
void pcs_k2_close(pcs_k2_device *device);

/* libfreenect2's CPU depth processor alone (cpu_depth.cpp), for timing
 * pcs's own decoder against it on the same packets. Needs libfreenect2's
 * source tree when acquire is built (LIBFREENECT2_SRC); without it
 * pcs_k2_cpu_depth_new fails saying so. */
typedef struct pcs_k2_cpu_depth pcs_k2_cpu_depth;

/* A processor with these tables (getDepthP0Tables' response, 512×424 x
 * and z tables, the 2048-entry lookup table) and depth up to
 * max_depth_m, both filters on. NULL on failure, the reason in `err`. */
pcs_k2_cpu_depth *pcs_k2_cpu_depth_new(const uint8_t *p0_response, size_t p0_len,
                                       const float *x_table, const float *z_table,
                                       const int16_t *lut, float max_depth_m, char *err,
                                       size_t err_len);

/* Decodes one raw depth packet; returns the ns it took, or -1 with the
 * reason in `err`. */
int64_t pcs_k2_cpu_depth_process(pcs_k2_cpu_depth *processor, const uint8_t *packet,
                                 size_t packet_len, char *err, size_t err_len);

/* Frees a processor; NULL is allowed. */
void pcs_k2_cpu_depth_free(pcs_k2_cpu_depth *processor);

#ifdef __cplusplus
}
#endif

#endif
