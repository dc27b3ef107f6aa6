/*
 * node_od.h - the node's side of the object dictionary (od.h): the od_app_t
 * through which od.c reads and writes a node_t. node.c hands it, with the
 * node as its ctx, to od_sdo_request(); nothing else uses it.
 */
#ifndef COCONTOUR_NODE_OD_H
#define COCONTOUR_NODE_OD_H

#include "od.h"

/* read: a const node_t *; write: a node_t *. */
extern const od_app_t node_od_app;

#endif /* COCONTOUR_NODE_OD_H */
