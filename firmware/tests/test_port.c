/*
 * test_port.c - what the SocketCAN port can be tested for without a bus:
 * a clear, actionable error for a missing interface or a kernel without
 * AF_CAN, the receive filter's errors, and safe closing.
 */
#include <string.h>

#include "check.h"
#include "port.h"

void test_port(void)
{
    port_t p;
    /* No such interface anywhere: the message names it and says what to do,
     * whether this kernel lacks AF_CAN or only the interface. */
    CHECK_EQ(port_open(&p, "cocontour-nx0"), -1);
    CHECK_MSG(strstr(p.error, "cocontour-nx0") != NULL, "%s", p.error);
    CHECK_MSG(strstr(p.error, "sudo ip link add dev cocontour-nx0 type vcan") != NULL, "%s",
              p.error);
    CHECK_MSG(strstr(p.error, "tools/vcan-run") != NULL, "%s", p.error);
    CHECK_EQ(p.fd, -1);
    CHECK_EQ(port_close(&p), 0);

    /* the receive filter: bad arguments and a closed socket say so */
    const node_rx_filter_t filters[2] = {{0x080u, 0x7FFu}, {0x800u, 0x7FFu}};
    CHECK_EQ(port_set_filter(&p, filters, 0), -1);
    CHECK_MSG(strstr(p.error, "cocontour-nx0") != NULL, "%s", p.error);
    CHECK_EQ(port_set_filter(&p, filters, 2), -1);
    CHECK_MSG(strstr(p.error, "id 0x800 mask 0x7ff is not an 11-bit filter") != NULL, "%s",
              p.error);
    CHECK_EQ(port_set_filter(&p, filters, 1), -1);
    CHECK_MSG(strstr(p.error, "CAN_RAW_FILTER") != NULL, "%s", p.error);

    CHECK_EQ(port_open(&p, "an-interface-name-too-long"), -1);
    CHECK_MSG(strstr(p.error, "an-interface-name-too-long") != NULL, "%s", p.error);
    CHECK_EQ(port_open(&p, ""), -1);
    CHECK_EQ(port_close(&p), 0);
}
